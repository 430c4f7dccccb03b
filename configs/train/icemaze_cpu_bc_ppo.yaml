# PPO fine-tuning of the cloned IceMaze policy (configs/train/icemaze_cpu_bc.yaml), PIRLNav-style: the critic
# warms up alone for 5 iterations (the cloned policy unchanged), then PPO with a 10x smaller policy rate.
# The seed's task throughout (no curriculum). Run after the BC run: init_from names its folder.
env: icemaze
reward: progress
init_from: runs/icemaze_bc
value_warmup_iterations: 5
iterations: 40
episodes_per_iteration: 16
actors: 1
envs_per_actor: 4
threads: 1
eval_every: 10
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
ppo: {ent_coef: 0.0, gamma: 0.99, gae_lambda: 0.95, learning_rate: 3.0e-4, policy_learning_rate: 3.0e-5, update_epochs: 4, num_minibatches: 4}
augment: {mode: none}
