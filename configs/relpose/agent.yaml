# The learned ImageNav agent over the frozen relative-pose network of models/imagenav_relpose (correlation fusion):
# behaviour cloning on the oracle's 8000 training-scene episodes, then 3 DAgger iterations of 200 episodes.
# Data: experiments/imagenav_relpose.sh collects datasets/imagenav_oracle_v2 and datasets/imagenav_oracle_test.
estimator: models/imagenav_relpose
datasets: [datasets/imagenav_oracle_v2]
validation_dataset: datasets/imagenav_oracle_test
memory: 0.9
epochs: 6
batch_size: 512
learning_rate: 1.0e-3
dagger_iterations: 3
dagger_episodes: 200
dagger_epochs: 2
dagger: {beta0: 0.5, decay: 0.5}  # the oracle's share in checkpoint k's episodes: 0.5 * 0.5**k
actors: 2
threads: 2
