# Weights & Biases. Offline (files in the run folder, `wandb sync` later) unless offline=false and
# the user has run `wandb login`.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: htmnet
  name: ${task_name}
  offline: true
  log_model: false
