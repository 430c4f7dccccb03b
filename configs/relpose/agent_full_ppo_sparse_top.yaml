# PPO fine-tuning of the imitation agent as agent_full_ppo_sparse.yaml (the same init, reward and frames), with the
# agent's own copy of the network's last encoder block and column map tuned by PPO over the frozen trunk
# (tune_top); the goal's read-out stays the frozen network's. The control for agent_full_ppo_sparse_top_ssl.yaml.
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
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2}
