# @package _global_
# Paper ablation "The role of each module": neither MSFM nor BFM, MSFM only, both.
#   python train.py sweep=modules experiment=transcg data.root=/path/to/transcg seed=1,2,3
# Each row sets two groups at once (decoder and fusion). Hydra's basic sweeper can only take
# the product of its parameters, so the pairs are the options of the config group
# sweep/modules_variant (files in sweeps/modules_variant/), and the sweep runs over that group:
#   neither   = decoder=plain fusion=none
#   msfm_only = decoder=msfm  fusion=none
#   msfm_bfm  = decoder=msfm  fusion=bottleneck (HTMNet)
# One row alone: python train.py sweep=modules sweep/modules_variant=msfm_only
defaults:
  - /sweep/modules_variant: msfm_bfm

task_name: sweep_modules

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      sweep/modules_variant: neither,msfm_only,msfm_bfm
  callbacks:
    sweep_tables:
      _target_: htmnet.sweeps.callback.SweepTables
      sweep: modules
