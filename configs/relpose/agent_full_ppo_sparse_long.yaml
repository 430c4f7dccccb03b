# More PPO for the shipped agent: 16 further iterations of the sparse-reward fine-tuning
# (configs/relpose/agent_full_ppo_sparse.yaml), from its last checkpoint, actor and critic both (so no critic
# warm-up). The optimizer starts afresh; everything else is that run's.
estimator: models/imagenav_relpose
init_from: runs/agent_full_ppo_sparse/checkpoints/ckpt_000010
datasets: []
validation_dataset: datasets/imagenav_oracle_full_test
memory: 0.9
epochs: 8
dagger_iterations: 0
ppo_iterations: 16
ppo_episodes: 32
reward: sparse
critic_warmup: 0
sample_actions: true
ppo: {learning_rate: 1.0e-4, num_minibatches: 4, update_epochs: 4, ent_coef: 0.01}
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2}
