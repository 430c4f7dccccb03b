# The learned agent over the frozen relative-pose network of models/imagenav_relpose with the confidence-weighted
# goal memory: each estimate weighed by the errors the fitted error model expects of it (a table over the bearing's
# resultant length and the estimated distance, models/imagenav_relpose/error_model.json), and the agent reads how
# sure the estimate and the fused goal are. Otherwise configs/relpose/agent_full.yaml's recipe (behaviour cloning on
# the oracle's training-scene episodes, then DAgger) on the full task, acting on the fast path (geom_detail: low).
# Data: STEP=collect bash experiments/goal_memory.sh.
estimator: models/imagenav_relpose
datasets: [datasets/imagenav_oracle_full_low]
validation_dataset: datasets/imagenav_oracle_full_test_low
memory: 0.9
confident_memory: {error_model: models/imagenav_relpose/error_model.json}
epochs: 8
batch_size: 512
learning_rate: 1.0e-3
dagger_iterations: 3
dagger_episodes: 120
dagger_epochs: 3
dagger: {beta0: 0.5, decay: 0.5}  # the oracle's share in checkpoint k's episodes: 0.5 * 0.5**k
actors: 2
threads: 2
env_config: {resolution: 64, difficulty: any, max_steps: 500, scene_split: v2, geom_detail: low}
