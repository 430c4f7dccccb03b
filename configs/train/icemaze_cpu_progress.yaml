# IceMaze, seed reward "progress" (shared/seeds/ice-maze-quadruped-ppo.txt), at CPU scale.
# The seed: PPO with clip 0.2, entropy 0.1, GAE lambda 1, 250-step trajectories, LSTM reset per trajectory.
env: icemaze
reward: progress
iterations: 60
episodes_per_iteration: 8
actors: 1
envs_per_actor: 2
eval_every: 20
eval_episodes: 10
env_config: {max_steps: 120}
model: {hidden_size: 256, critic: state_value, value_head: scalar}
ppo: {ent_coef: 0.1, gae_lambda: 1.0, learning_rate: 3.0e-4}
augment: {mode: none}
