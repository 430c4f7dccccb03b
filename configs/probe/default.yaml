# The default probe job (paper appendix D), sized for a 2-core CPU: 4000 probe-train views from the 72 training
# scenes, 1000 validation views from the 14 held-out test scenes, 64 px; 60 epochs of Adam 1e-3 with cosine
# annealing, RandomResizedCrop + horizontal flip, early stopping on validation top-1.
data:
  name: imagenav-probe-v1
  seed: 0
  resolution: 64
  train_images: 4000
  val_images: 1000
  min_inside: 1.5
probe:
  epochs: 60
  lr: 0.001
  batch_size: 256
  patience: 15
  trials: 1          # the paper averages 3 trials (Table 2); set 3 where time allows
out: outputs/probe
