# ImageNav imitation at CPU scale, step 2: DAgger from the behaviour-cloned agent (init_from: its checkpoint, given on the command line).
# Iteration k: the actors play the mixture (oracle with probability beta_k = 0.5 * 0.5^k, else policy k) into the
# run's dataset, with the oracle's action stored at every step; the learner then clones the oracle labels of
# every stored episode so far: the oracle dataset plus the run's own (the aggregate is the store).
#   navpipe train --config configs/train/imagenav_cpu_dagger.yaml --run runs/imagenav_dagger \
#     init_from=runs/imagenav_bc_mid/checkpoints/ckpt_000030
algo: dagger
iterations: 8
episodes_per_iteration: 200
eval_every: 4
eval_episodes: 100
actors: 2
envs_per_actor: 1
threads: 2
env_config:
  resolution: 64
  difficulty: easy
  max_steps: 100
  layout: {min_rooms: 2, max_rooms: 3}
  scene_split: v2
model: {encoder: small_cnn, hidden_size: 256, memory: none, goal_fusion: mid, aux_head: true}
augment: {mode: none}
dagger: {beta0: 0.5, decay: 0.5}
imitation:
  datasets: [datasets/imagenav_oracle_v2]
  label: info.oracle_action
  validation_dataset: datasets/imagenav_oracle_test
  validation_episodes: 200
  in_memory: true
  steps_per_iteration: 100
  batch_episodes: 32
  frames_per_episode: 8
  aux_weight: 0.5
  pairs_per_episode: 4
ppo: {learning_rate: 5.0e-4}
