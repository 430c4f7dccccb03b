# The relative-pose network of configs/relpose/correlation.yaml retrained for the full task, where goals lie up to
# 10 m away and usually in another room: pairs up to 10 m apart from the oracle's episodes in 3-8 room training
# apartments (every difficulty), distance bins out to 10 m, held-out pairs from the test scenes' episodes of that
# task (experiments/imagenav_full_task.sh collects both).
datasets: [datasets/imagenav_oracle_full]
eval_dataset: datasets/imagenav_oracle_full_test
fusion: correlation
frame_stride: 2
scenes_per_batch: 8
frames_per_scene: 24
band: [0.0, 10.0]
max_distance: 10.0
distance_bins: 40
eval_band: [1.0, 10.0]
eval_pairs: 3000
minutes: 0  # no wall-clock budget: a step budget gives the same network on any machine and under any load
max_steps: 900  # what 25 minutes gave on the 2 idle cores
eval_every: 100
learning_rate: 1.0e-3
threads: 1
