# IceMaze at CPU scale, the recipe that learns: the seed's progress reward (+1 closer, -2 otherwise), an LSTM
# policy on the occupancy grid, goal delta and IMU (no camera: render_images false), a bounded command head with
# a small state-independent starting noise (std 0.3; the filtered gait takes 0.5), running observation
# normalisation, and a reverse curriculum of start positions (near the goal first, the seed's start last).
# Evaluation always plays the seed's task: env_config alone, start at the top, ice with the 50% swap.
env: icemaze
reward: progress
iterations: 300
episodes_per_iteration: 16
actors: 1
envs_per_actor: 4
threads: 1
eval_every: 25
eval_episodes: 20
env_config: {max_steps: 120, render_images: false}
model:
  hidden_size: 128
  critic: state_value
  value_head: scalar
  memory: lstm
  action_head: bounded
  obs_norm: true
  use_images: false
  init_log_std: -1.2
ppo: {ent_coef: 0.0, gamma: 0.99, gae_lambda: 0.95, learning_rate: 3.0e-4, update_epochs: 4, num_minibatches: 4}
augment: {mode: none}
curriculum:
  - {start: 0, name: near-goal, env: {start_from_goal: [0.0, 0.35]}}
  - {start: 25, name: half-way, env: {start_from_goal: [0.0, 0.7]}}
  - {start: 60, name: anywhere, env: {start_from_goal: [0.0, 1.0]}}
  - {start: 100, name: seed-start, env: {}}
