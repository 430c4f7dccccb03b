# Relative pose (bearing, distance, yaw of panorama B from panorama A) from pairs of stored frames, correlation
# fusion (a cost volume over circular shifts). Training frames: the oracle's episodes in scene_split v2's 2000
# training apartments; held-out pairs: the oracle's episodes in the 14 test scenes (experiments/imagenav_relpose.sh
# collects both).
datasets: [datasets/imagenav_oracle_v2]
eval_dataset: datasets/imagenav_oracle_test
fusion: correlation
frame_stride: 2
scenes_per_batch: 8
frames_per_scene: 24
band: [0.0, 4.0]
eval_band: [1.0, 3.5]
eval_pairs: 3000
minutes: 40
eval_every: 100
learning_rate: 1.0e-3
threads: 2
