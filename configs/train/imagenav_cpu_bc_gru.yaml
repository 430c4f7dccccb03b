# Ablation of configs/train/imagenav_cpu_bc.yaml: whole episodes through the paper's GRU instead of
# frame-level batches for a feed-forward core; same data, fusion, heads and optimiser.
# Data: `navpipe collect --env imagenav --policy oracle --episodes 8000 --actors 2 --format mcap
#   --out datasets/imagenav_oracle_v2 --seed 1 --episodes-per-shard 100 resolution=64 difficulty=easy max_steps=100
#   layout.min_rooms=2 layout.max_rooms=3 scene_split=v2`  (2000 training apartments; the test scenes are v1's)
# Held-out labels: the same with --policy oracle --episodes 200 --split test --seed 2 --out datasets/imagenav_oracle_test
# The agent: small CNN, mid-level goal fusion, a feed-forward core (frames are independent samples), and a
# goal distance/bearing head trained on the stored labels and on panorama pairs.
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
model: {encoder: small_cnn, hidden_size: 256, memory: gru, goal_fusion: mid, aux_head: true}
augment: {mode: none}
imitation:
  datasets: [datasets/imagenav_oracle_v2]
  validation_dataset: datasets/imagenav_oracle_test
  validation_episodes: 200
  in_memory: false  # streams, so that it fits in RAM beside the frame-level run
  steps_per_iteration: 100
  batch_episodes: 12  # ~280 frames per step, as 32 x 8
  aux_weight: 0.5
  pairs_per_episode: 4
ppo: {learning_rate: 5.0e-4}
