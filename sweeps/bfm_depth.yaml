# @package _global_
# Paper ablation "Number of bottleneck fusion modules": a stack of 2, 4 or 6 Transformer-Mamba
# blocks at the bottleneck (bfm.depth; 4 is the paper's choice).
#   python train.py sweep=bfm_depth experiment=transcg data.root=/path/to/transcg seed=1,2,3
defaults:
  - override /fusion: bottleneck

task_name: sweep_bfm_depth

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      bfm.depth: 2,4,6
  callbacks:
    sweep_tables:
      _target_: htmnet.sweep_callback.SweepTables
      sweep: bfm_depth
