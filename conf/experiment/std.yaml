# @package _global_
# Paper setting on STD (Tab. 3): train on STD-CatKnown, test on CatKnown and CatNovel; the loss
# covers every material (the paper's "Limits" section).
# python train.py experiment=std data.root=/path/to/STD
defaults:
  - override /data: std
task_name: std
data:
  image_size: [240, 320]
  batch_size: 8
trainer:
  max_epochs: 40
