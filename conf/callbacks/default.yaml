model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch{epoch:03d}-rmse{val/rmse:.4f}"
  auto_insert_metric_name: false
  monitor: val/rmse
  mode: min
  save_top_k: 1
  save_last: false
# last.ckpt: the state after every epoch (what ckpt_path= resumes from)
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
learning_rate_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
validation_images:
  _target_: htmnet.callbacks.ValidationImageLogger
  num_images: 4
