# agent_full_ppo_sparse.yaml again with another seed (its PPO episodes, minibatch order and critic's start): the
# run-to-run spread of sparse PPO from the same imitation checkpoint, against which the other PPO rows are read.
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
seed: 1
