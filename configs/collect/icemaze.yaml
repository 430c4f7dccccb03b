# navpipe collect --config configs/collect/icemaze.yaml  (flags and key=value overrides win over this file)
env: icemaze
policy: oracle
episodes: 4
actors: 2
envs_per_actor: 1
formats: [lerobot, mcap]
out: icemaze
seed: 0
episodes_per_shard: 8
env_config:
  max_steps: 250
