# Imitation from stored oracle labels, a lever: pretrain the encoder on geometry alone, then clone. No action loss (action_weight 0): the
# distance/bearing head regresses the stored goal's distance and bearing on 8 frames of each episode and the
# relative distance and bearing of 8 panorama pairs of one episode (labels from the stored poses). The agent is
# configs/train/imagenav_cpu_bc.yaml's; a BC run then starts from it (init_from). No SR evaluation: this agent's
# policy head is untrained.
algo: bc
iterations: 5
eval_every: 0
eval_episodes: 0
actors: 2
threads: 2
env_config:
  resolution: 64
  difficulty: easy
  max_steps: 100
  layout: {min_rooms: 2, max_rooms: 3}
  scene_split: v2
model: {encoder: small_cnn, hidden_size: 256, memory: none, goal_fusion: mid, aux_head: true}
augment: {mode: none}
imitation:
  datasets: [datasets/imagenav_oracle_v2]
  validation_dataset: datasets/imagenav_oracle_test
  validation_episodes: 200
  in_memory: true
  steps_per_iteration: 100
  batch_episodes: 32
  frames_per_episode: 8
  action_weight: 0.0
  aux_weight: 1.0
  pairs_per_episode: 8
ppo: {learning_rate: 5.0e-4}
