# PPO fine-tuning of the imitation agent (configs/relpose/agent_full.yaml, its last DAgger checkpoint) on the
# full task with the paper's sparse reward, recomputed from stored info: Table 1 row 7 at this scale
# (agent_full_ppo_sparse_ssl.yaml adds the self-supervised loss).
estimator: models/imagenav_relpose
init_from: runs/agent_full/checkpoints/ckpt_000003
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
