# Table 1 row 7: episodic augmentation, sparse reward (no shaping)
# Paper scale (section 5.1, Table 3): 128 px panoramas, the half-width ResNet18, 500-step episodes, all
# difficulties, 72 training scenes. 400M frames at ~8k frames per update is ~50k iterations (18K GPU-hours for
# Table 1 in the paper); set iterations and actors to what your machine affords.
iterations: 50000
episodes_per_iteration: 64
actors: 16
envs_per_actor: 4
eval_every: 100
eval_episodes: 300
env_config:
  resolution: 128
  difficulty: any
  max_steps: 500
model: {encoder: resnet18_half, hidden_size: 512}
reward: sparse
augment: {mode: episodic, strong_in_rl: false}
ssl: {enabled: false}
