# agent_full_ppo_sparse_top.yaml with the paper's self-supervised loss beside PPO (Table 1 row 8's recipe): strong
# augmentations, InfoNCE against an EMA branch, on the tuned top's column features pooled over the strip.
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
tune_top: true
ssl: {enabled: true, batch_size: 64}
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2}
