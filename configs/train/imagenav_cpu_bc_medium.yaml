# ImageNav imitation on MEDIUM (3-5 m geodesic): configs/train/imagenav_cpu_bc.yaml's recipe, unchanged, on MEDIUM oracle
# episodes from the 2000 v2 training apartments, evaluated on 100 MEDIUM test episodes.
# Data: navpipe collect --env imagenav --policy oracle --episodes 3000 --actors 2 --format mcap
#   --out datasets/imagenav_oracle_medium_v2 --seed 3 --episodes-per-shard 100 resolution=64 difficulty=medium
#   max_steps=100 layout.min_rooms=2 layout.max_rooms=3 scene_split=v2
algo: bc
iterations: 10
eval_every: 10
eval_episodes: 100
actors: 2
threads: 2
env_config:
  resolution: 64
  difficulty: medium
  max_steps: 100
  layout: {min_rooms: 2, max_rooms: 3}
  scene_split: v2
model: {encoder: small_cnn, hidden_size: 256, memory: none, goal_fusion: mid, aux_head: true}
augment: {mode: none}
imitation:
  datasets: [datasets/imagenav_oracle_medium_v2]
  validation_dataset: datasets/imagenav_oracle_medium_test
  validation_episodes: 200
  in_memory: true
  steps_per_iteration: 100
  batch_episodes: 32
  frames_per_episode: 8
  aux_weight: 0.5
  pairs_per_episode: 4
ppo: {learning_rate: 5.0e-4}
