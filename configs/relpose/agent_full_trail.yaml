# agent_full.yaml with the Trail as a further input (where the agent has been around it, how often it was blocked,
# what it did lately), the memory that tells a wall it keeps walking into or a loop. On the full task: 3-8 room
# apartments, every difficulty, 500-step episodes (the standard protocol's rules). Behaviour cloning on the
# oracle's training-scene episodes, then DAgger. Data: STEP=collect bash experiments/imagenav_full_task.sh.
estimator: models/imagenav_relpose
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
trail: true
