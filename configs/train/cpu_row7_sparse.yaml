# Table 1 row 7: episodic augmentation, sparse reward (no shaping)
# CPU scale (2 cores, about an hour): small apartments, EASY episodes, 64 px, the small CNN.
# Deviations from the paper (Table 3), for this budget: lr 3e-4 (paper 1.25e-4), 100-step episodes (paper 500),
# hidden 256 (paper 512), 32 complete episodes per update (paper: 32 GPUs x 4 envs x 64-step rollouts).
iterations: 80
episodes_per_iteration: 32
actors: 2
envs_per_actor: 2
eval_every: 20
eval_episodes: 40
env_config:
  resolution: 64
  difficulty: easy
  max_steps: 100
  layout: {min_rooms: 2, max_rooms: 3}
model: {encoder: small_cnn, hidden_size: 256}
ppo: {learning_rate: 3.0e-4}
reward: sparse
augment: {mode: episodic, strong_in_rl: false}
ssl: {enabled: false}
