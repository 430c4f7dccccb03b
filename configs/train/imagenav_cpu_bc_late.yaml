# Ablation of configs/train/imagenav_cpu_bc.yaml: the paper's late goal fusion (goal views averaged),
# no distance/bearing head, no pairs; same data, frames, optimiser and schedule. Streams the shards (in_memory
# off) so that both runs fit in this machine's RAM side by side; the comparison is per gradient step.
algo: bc
iterations: 30
eval_every: 10
eval_episodes: 100
actors: 2
threads: 2
env_config:
  resolution: 64
  difficulty: easy
  max_steps: 100
  layout: {min_rooms: 2, max_rooms: 3}
  scene_split: v2
model: {encoder: small_cnn, hidden_size: 256, memory: none, goal_fusion: late}
augment: {mode: none}
imitation:
  datasets: [datasets/imagenav_oracle_v2]
  validation_dataset: datasets/imagenav_oracle_test
  validation_episodes: 200
  steps_per_iteration: 100
  batch_episodes: 32
  frames_per_episode: 8
ppo: {learning_rate: 5.0e-4}
