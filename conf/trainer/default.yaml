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
fast_dev_run: false          # true: one batch of each split, nothing written (a quick check)
limit_train_batches: null    # null = all; an int = that many batches, a float = that fraction
limit_val_batches: null
limit_test_batches: null
num_sanity_val_steps: 2
