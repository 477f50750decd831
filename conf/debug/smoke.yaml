# @package _global_
# A tiny, complete run for tests and sweep checks: small images, a few steps, real checkpoints,
# logs and metrics.json. Finishes in well under a minute on a 2-core CPU.
data:
  image_size: [64, 80]
  batch_size: 2
  num_workers: 0
trainer:
  max_epochs: 2
  limit_train_batches: 3
  limit_val_batches: 2
  limit_test_batches: 2
  log_every_n_steps: 1
callbacks:
  progress_bar: null
bench:
  image_size: [64, 80]
  batch_size: 2
  warmup: 1
  repeats: 2
