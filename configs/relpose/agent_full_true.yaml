# The privileged row: the learned agent of configs/relpose/agent_full.yaml given the true goal bearing and
# distance instead of the network's estimate (PointNav's GPS and compass), on the same full task and data.
estimator: models/imagenav_relpose
datasets: [datasets/imagenav_oracle_full]
validation_dataset: datasets/imagenav_oracle_full_test
goal: "true"
memory: 0.9
epochs: 8
batch_size: 512
learning_rate: 1.0e-3
dagger_iterations: 3
dagger_episodes: 120
dagger_epochs: 3
dagger: {beta0: 0.5, decay: 0.5}
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2}
