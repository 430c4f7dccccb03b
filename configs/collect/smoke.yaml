# A tiny ImageNav collection for a quick look: 16 px views, 60-step episodes.
env: imagenav
policy: oracle
episodes: 4
actors: 2
formats: [lerobot, mcap]
out: imagenav-smoke
episodes_per_shard: 2
env_config:
  resolution: 16
  max_steps: 60
