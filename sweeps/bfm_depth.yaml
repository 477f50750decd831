# @package _global_
# Paper ablation "Number of bottleneck fusion modules", crossed with the fusion: bfm.depth = 2, 4
# or 6 Transformer-Mamba blocks stacked at the bottleneck (BF; 4 is the paper's choice) or spread
# over the stages deepest-first (LWF; 4 = one per stage, the paper's LWF), and the no-fusion row.
#   python train.py sweep=bfm_depth experiment=transcg data.root=/path/to/transcg seed=1,2,3
# Each row sets the fusion group and bfm.depth at once, so the rows are the options of the config
# group sweep/bfm_depth_variant (files in sweeps/bfm_depth_variant/):
#   none = fusion=none;  bf2 / bf4 / bf6 = fusion=bottleneck bfm.depth=2/4/6;
#   lwf2 / lwf4 / lwf6 = fusion=layerwise bfm.depth=2/4/6
# Only the paper's BF rows: python train.py sweep=bfm_depth sweep/bfm_depth_variant=bf2,bf4,bf6
defaults:
  - /sweep/bfm_depth_variant: bf4

task_name: sweep_bfm_depth

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      sweep/bfm_depth_variant: none,bf2,bf4,bf6,lwf2,lwf4,lwf6
  callbacks:
    sweep_tables:
      _target_: htmnet.sweeps.callback.SweepTables
      sweep: bfm_depth
