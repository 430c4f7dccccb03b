# ImageNav imitation at CPU scale, step 3: PPO fine-tuning of the imitation agent (PIRLNav's recipe): the critic warms up alone for 3
# iterations (the cloned policy unchanged), then PPO with a 10x smaller policy learning rate, dense reward
# (paper eq. 2). init_from names the BC or DAgger checkpoint, e.g.
#   navpipe train --config configs/train/imagenav_cpu_bc_ppo.yaml --run runs/imagenav_bc_ppo \
#     init_from=runs/imagenav_dagger/checkpoints/ckpt_000008
# The architecture comes from that checkpoint; the model block below only records it.
reward: dense
value_warmup_iterations: 3
iterations: 20
episodes_per_iteration: 32
actors: 2
envs_per_actor: 1
threads: 2
eval_every: 10
eval_episodes: 100
env_config:
  resolution: 64
  difficulty: easy
  max_steps: 100
  layout: {min_rooms: 2, max_rooms: 3}
  scene_split: v2
model: {encoder: small_cnn, hidden_size: 256, memory: none, goal_fusion: mid, aux_head: true}
augment: {mode: none}
ppo: {learning_rate: 3.0e-4, policy_learning_rate: 3.0e-5, ent_coef: 0.01}
