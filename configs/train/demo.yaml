# The README's main job (`make demo`): a few minutes of training at CPU scale, enough to run every stage of the
# pipeline end to end, not to learn the task (docs/RESULTS.md has the longer runs and their honest numbers).
iterations: 6
episodes_per_iteration: 16
actors: 1
envs_per_actor: 2
eval_every: 0
eval_episodes: 20
env_config:
  resolution: 64
  difficulty: easy
  max_steps: 100
  layout: {min_rooms: 2, max_rooms: 3}
model: {encoder: small_cnn, hidden_size: 256}
ppo: {learning_rate: 3.0e-4, ent_coef: 0.05}
reward: dense
augment: {mode: episodic}
ssl: {enabled: true, batch_size: 32}
threads: 1
