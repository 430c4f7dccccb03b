# PPO fine-tuning of the confident-memory imitation agent (configs/relpose/agent_full_confident.yaml, its last DAgger
# checkpoint) with the paper's sparse reward: configs/relpose/agent_full_ppo_sparse.yaml's recipe on the fast path.
estimator: models/imagenav_relpose
init_from: runs/agent_full_confident/checkpoints/ckpt_000003
datasets: []
validation_dataset: datasets/imagenav_oracle_full_test_low
memory: 0.9
confident_memory: {error_model: models/imagenav_relpose/error_model.json}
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
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2, geom_detail: low}
