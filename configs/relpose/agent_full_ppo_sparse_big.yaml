# Larger and faster PPO steps for the shipped agent: from the sparse run's last checkpoint
# (configs/relpose/agent_full_ppo_sparse.yaml, actor and critic), 20 iterations of 64 sampled episodes at a
# learning rate of 3e-4 (that run: 32 episodes at 1e-4, whose updates moved the policy little: approx KL ~0.002,
# clip fraction ~0.02). The optimizer starts afresh; everything else is that run's.
estimator: models/imagenav_relpose
init_from: runs/agent_full_ppo_sparse/checkpoints/ckpt_000010
datasets: []
validation_dataset: datasets/imagenav_oracle_full_test
memory: 0.9
epochs: 8
dagger_iterations: 0
ppo_iterations: 20
ppo_episodes: 64
reward: sparse
critic_warmup: 0
sample_actions: true
ppo: {learning_rate: 3.0e-4, num_minibatches: 8, update_epochs: 4, ent_coef: 0.01}
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2}
