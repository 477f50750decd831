# @package _global_
# Paper setting on ClearGrasp (Tab. 2): train on the synthetic train objects, test on real data.
# python train.py experiment=cleargrasp data.root=/path/to/cleargrasp
defaults:
  - override /data: cleargrasp
task_name: cleargrasp
data:
  image_size: [240, 320]
  batch_size: 8
trainer:
  max_epochs: 40
