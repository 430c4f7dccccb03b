# agent_full_ppo_sparse.yaml's PPO fine-tuning (sparse reward, 10 iterations of 32 episodes, from the same imitation
# checkpoint) with success judged at 0.75 m in training, the oracle's own stopping distance, in place of the
# test's 1 m: a STOP between the two earns nothing here, so the agent learns to stop nearer than the test asks,
# with its estimate's error as the margin (the shipped agent stops too far in 47 of 420 test episodes).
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
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2, success_distance: 0.75}
