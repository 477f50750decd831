# @package _global_
# Paper setting on TransCG (Tab. 1): 320x240, AdamW lr 1e-3, batch 8, 40 epochs.
# python train.py experiment=transcg data.root=/path/to/transcg
defaults:
  - override /data: transcg
task_name: transcg
data:
  image_size: [240, 320]
  batch_size: 8
trainer:
  max_epochs: 40
