# Sparse PPO fine-tuning, as configs/relpose/agent_full_ppo_sparse.yaml, of the imitation agent over the network
# trained on the agent's own frames too (configs/relpose/agent_full_onpolicy.yaml, its last DAgger checkpoint).
estimator: runs/relpose_onpolicy
init_from: runs/agent_full_onpolicy/checkpoints/ckpt_000003
datasets: []
validation_dataset: datasets/imagenav_oracle_full_test
memory: 0.9
epochs: 8
dagger_iterations: 0
ppo_iterations: 10
ppo_episodes: 32
reward: sparse
critic_warmup: 2
sample_actions: true
ppo: {learning_rate: 1.0e-4, num_minibatches: 4, update_epochs: 4, ent_coef: 0.01}
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2}
