# Checkpoints are written under a temporary name and renamed into place (htmnet.train.checkpointing):
# a run killed while writing keeps its previous last.ckpt.
model_checkpoint:
  _target_: htmnet.train.checkpointing.RunCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch{epoch:03d}-rmse{val/rmse:.4f}"
  auto_insert_metric_name: false
  monitor: val/rmse
  mode: min
  save_top_k: 1
  save_last: false
# last.ckpt: the whole training state (what ckpt_path= resumes from), after every epoch and, with
# every_n_train_steps=N, after every N optimiser steps as well: a run killed mid-epoch then
# repeats at most N-1 steps, and resumes from any of them to the uninterrupted run's result.
last_checkpoint:
  _target_: htmnet.train.checkpointing.RunCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
  every_n_epochs: 1
  every_n_train_steps: null
# SIGTERM / SIGUSR1 (a scheduler preempting the job) during training: the current step saved to
# last.ckpt, one line naming it, exit status 128 + the signal (htmnet.train.preemption)
preemption:
  _target_: htmnet.train.preemption.PreemptionCheckpoint
  path: ${paths.output_dir}/checkpoints/last.ckpt
# the RNG states (drop-path, dropout) in every checkpoint, restored on resume
rng_state:
  _target_: htmnet.train.checkpointing.RngStateCheckpoint
learning_rate_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
validation_images:
  _target_: htmnet.train.callbacks.ValidationImageLogger
  num_images: 4
