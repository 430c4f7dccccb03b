# navpipe collect --config configs/collect/imagenav.yaml  (flags and key=value overrides win over this file)
env: imagenav
policy: random
episodes: 8
actors: 2
envs_per_actor: 1
formats: [lerobot, mcap]
out: imagenav
seed: 0
episodes_per_shard: 16
env_config:
  resolution: 64
  max_steps: 500
  reward: dense
  difficulty: any
