# @package _global_
# Paper Tab. 1-3: HTMNet against the baselines that can be run here — the raw sensor depth,
# OpenCV inpainting, and the TDCNet-like network (HTMNet's encoder and decoder with the two
# branches added at every stage, no fusion module). Pick the dataset with experiment=:
#   python train.py sweep=main experiment=transcg data.root=/path/to/transcg        (Tab. 1)
#   python train.py sweep=main experiment=cleargrasp data.root=/path/to/cleargrasp  (Tab. 2)
#   python train.py sweep=main experiment=std data.root=/path/to/STD                (Tab. 3)
# The rows are the options of the config group sweep/main_variant (files in sweeps/main_variant/),
# because a row sets the model and the fusion together:
#   raw_depth   = model=raw_depth
#   inpaint     = model=inpaint
#   tdcnet_like = model=htmnet fusion=none
#   htmnet      = model=htmnet fusion=bottleneck (ours)
# The two baselines have no parameters: they are evaluated without training.
defaults:
  - /sweep/main_variant: htmnet

task_name: sweep_main

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      sweep/main_variant: raw_depth,inpaint,tdcnet_like,htmnet
  callbacks:
    sweep_tables:
      _target_: htmnet.sweeps.callback.SweepTables
      sweep: main
