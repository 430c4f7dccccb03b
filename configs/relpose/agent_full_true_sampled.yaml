# The privileged agent (configs/relpose/agent_full_true.yaml: the true goal vector instead of the estimate) playing
# sampled actions, as the shipped agent does: its last DAgger checkpoint repackaged with sample_actions (checkpoint
# 0, no training), to compare with agent_full_sampled on navigation alone.
estimator: models/imagenav_relpose
init_from: runs/agent_full_true/checkpoints/ckpt_000003
goal: "true"
datasets: []
validation_dataset: datasets/imagenav_oracle_full_test
memory: 0.9
dagger_iterations: 0
ppo_iterations: 0
sample_actions: true
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2}
