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
      table:  # the table's layout and the paper's numbers (htmnet.sweeps.layout)
        title: The role of each module
        row_key: sweep/modules_variant
        label_headers: [MSFM, BFM]
        columns: [rmse, rel, mae, delta_1.05, delta_1.10, delta_1.25]
        rows:  # row_key value: the network it builds (htmnet.models.variants) and its label cells, in the paper's order
          neither: {variant: no_fusion_no_msfm, label: ["", ""]}
          msfm_only: {variant: no_fusion, label: [✓, ""]}
          msfm_bfm: {variant: bf4, label: [✓, ✓]}
        paper:  # per dataset (the jobs' data=); null: a cell the paper does not give
          transcg:
            caption: 'ablation table "The role of different modules on TransCG dataset"'
            rows:
              - {label: ["", ""], values: [0.013, 0.018, 0.008, 91.82, 97.74, 99.86]}
              - {label: [✓, ""], values: [0.012, 0.018, 0.008, 92.35, 98.14, 99.89]}
              - {label: [✓, ✓], values: [0.012, 0.018, 0.008, 92.40, 98.17, 99.87]}
