# @package _global_
# ClearPose (not in the paper; the lineage's cross-dataset test set): train on its train split
# (set1 scenes 1-4, sets 4-7 scenes 1-5) with the paper's schedule, test on all six test categories.
# python train.py experiment=clearpose data.root=/path/to/clearpose [data.split=new-background]
defaults:
  - override /data: clearpose
task_name: clearpose
data:
  image_size: [240, 320]
  batch_size: 8
trainer:
  max_epochs: 40
