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
      table:  # the table's layout and the paper's numbers (htmnet.sweeps.layout)
        title: 'Number of fusion blocks (bfm.depth), bottleneck and layer-wise'
        row_key: sweep/bfm_depth_variant
        label_headers: [Fusion, Num.]
        columns: [rmse, rel, mae, delta_1.05, delta_1.10, delta_1.25]
        rows:  # row_key value: the network it builds (htmnet.models.variants) and its label cells, in the paper's order
          none: {variant: no_fusion, label: [no fusion, 0]}
          bf2: {variant: bf2, label: [BF, 2]}
          bf4: {variant: bf4, label: [BF, 4]}
          bf6: {variant: bf6, label: [BF, 6]}
          lwf2: {variant: lwf2, label: [LWF, 2]}
          lwf4: {variant: lwf4, label: [LWF, 4]}
          lwf6: {variant: lwf6, label: [LWF, 6]}
        paper:  # per dataset (the jobs' data=); null: a cell the paper does not give
          transcg:
            caption: 'ablation table "Performance comparison of different number of bottleneck fusion modules on TransCG dataset"; LWF (one block per stage) and no fusion from the fusion-methods and modules tables; the paper has no LWF with 2 or 6 blocks'
            rows:
              - {label: [no fusion, 0], values: [0.012, 0.018, 0.008, 92.35, 98.14, 99.89]}
              - {label: [BF, 2], values: [0.012, 0.018, 0.008, 92.21, 97.85, 99.89]}
              - {label: [BF, 4], values: [0.012, 0.018, 0.008, 92.40, 98.17, 99.87]}
              - {label: [BF, 6], values: [0.012, 0.018, 0.008, 92.34, 98.04, 99.89]}
              - {label: [LWF, 4], values: [0.012, 0.018, 0.008, 92.51, 97.94, 99.85]}
