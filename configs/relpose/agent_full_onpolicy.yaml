# The learned ImageNav agent of agent_full.yaml over the network trained on the agent's own frames too
# (configs/relpose/correlation_onpolicy.yaml): BC on the oracle's training-scene episodes, then DAgger.
estimator: runs/relpose_onpolicy
datasets: [datasets/imagenav_oracle_full]
validation_dataset: datasets/imagenav_oracle_full_test
memory: 0.9
epochs: 8
batch_size: 512
learning_rate: 1.0e-3
dagger_iterations: 3
dagger_episodes: 120
dagger_epochs: 3
dagger: {beta0: 0.5, decay: 0.5}  # the oracle's share in checkpoint k's episodes: 0.5 * 0.5**k
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2}
