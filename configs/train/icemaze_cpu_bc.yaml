# IceMaze behaviour cloning (an imitation row of its own, never the PPO result): the agent of
# configs/train/icemaze_cpu_learns.yaml cloned from stored episodes of the adaptive scripted policy, the env's
# oracle. Make the labelled dataset first (the seed's task, 160 episodes, seeds 1000+ so none is an eval seed):
#   navpipe collect --env icemaze --policy oracle --episodes 160 --actors 1 --seed 1000 \
#     --out runs/icemaze_oracle_160 --format mcap max_steps=120 render_images=false
env: icemaze
algo: bc
reward: progress  # only for the logs' evaluations; BC reads no reward
iterations: 40
eval_every: 10
eval_episodes: 20
threads: 1
env_config: {max_steps: 120, render_images: false}
imitation: {datasets: [runs/icemaze_oracle_160], steps_per_iteration: 20, batch_episodes: 8, shuffle_buffer: 64}
model:
  hidden_size: 128
  critic: state_value
  value_head: scalar
  memory: lstm
  action_head: bounded
  obs_norm: true
  use_images: false
  init_log_std: -1.2
ppo: {learning_rate: 1.0e-3}
augment: {mode: none}
