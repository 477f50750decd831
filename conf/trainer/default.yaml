# Lightning Trainer. accelerator=auto uses a GPU when there is one.
_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
precision: 32-true
max_epochs: 40
log_every_n_steps: 10
check_val_every_n_epoch: 1
gradient_clip_val: null
deterministic: false
benchmark: false
