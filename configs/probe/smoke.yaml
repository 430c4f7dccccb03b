# A quick look at the probe pipeline end to end (~1 minute on 2 cores): a small probe set from 12 training and
# 4 test scenes, 10 epochs. Numbers from it are noisy; use configs/probe/default.yaml for the table.
data:
  name: imagenav-probe-smoke
  train_images: 600
  val_images: 200
  num_train_scenes: 12
  num_test_scenes: 4
probe:
  epochs: 10
  patience: 0
out: outputs/probe-smoke
