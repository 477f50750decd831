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
      table:  # the table's layout and the paper's numbers (htmnet.sweeps.layout)
        title: HTMNet against the baselines
        row_key: sweep/main_variant
        label_headers: [Method]
        columns: [rmse, rel, mae, delta_1.05, delta_1.10, delta_1.25]
        rows:  # row_key value: the network it builds (htmnet.models.variants) and its label cells, in the paper's order
          raw_depth: {variant: raw_depth, label: [Raw depth]}
          inpaint: {variant: inpaint, label: [OpenCV inpainting]}
          tdcnet_like: {variant: no_fusion, label: [TDCNet-like (no fusion)]}
          htmnet: {variant: bf4, label: [HTMNet (ours)]}
        paper:  # per dataset (the jobs' data=); null: a cell the paper does not give
          transcg:
            caption: 'Tab. 1 "Performance comparison of different methods on TransCG dataset"'
            rows:
              - {label: [CG], values: [0.054, 0.083, 0.037, 50.48, 68.68, 95.28]}
              - {label: [DFNet], values: [0.018, 0.027, 0.012, 83.76, 95.67, 99.71]}
              - {label: [LIDF], values: [0.019, 0.034, 0.015, 78.22, 94.26, 99.80]}
              - {label: [TCRNet], values: [0.017, 0.020, 0.010, 88.96, 96.94, 99.87]}
              - {label: [TranspareNet], values: [0.026, 0.023, 0.013, 88.45, 96.25, 99.42]}
              - {label: [FDCT], values: [0.015, 0.022, 0.010, 88.18, 97.15, 99.81]}
              - {label: [TODE-Trans], values: [0.013, 0.019, 0.008, 90.43, 97.39, 99.81]}
              - {label: [DualTransNet], values: [0.012, 0.018, 0.008, 92.37, 97.98, 99.81]}
              - {label: [TDCNet], values: [0.012, 0.017, 0.008, 92.25, 97.86, 99.84]}
              - {label: [HTMNet (ours)], values: [0.012, 0.018, 0.008, 92.40, 98.17, 99.87]}
          cleargrasp:
            caption: 'Tab. 2 "Comparison of different methods on real-world ClearGrasp dataset"'
            rows:
              - {label: [CG], values: [0.037, 0.049, 0.027, 74.30, 88.47, 96.27]}
              - {label: [DFNet], values: [0.026, 0.037, 0.020, 76.69, 92.26, 99.09]}
              - {label: [FDCT], values: [0.028, 0.038, 0.021, 76.45, 93.36, 98.95]}
              - {label: [TDCNet], values: [0.022, 0.031, 0.017, 82.26, 95.83, 99.85]}
              - {label: [DITR], values: [0.019, 0.030, 0.012, 85.11, 94.20, 98.92]}
              - {label: [HTMNet (ours)], values: [0.020, 0.026, 0.015, 86.32, 96.32, 99.67]}
          std:
            caption: 'Tab. 3 "Comparison of different methods on real-world STD dataset"'
            rows:
              - {label: [DFNet], values: [0.025, 0.026, 0.016, 87.60, 95.92, 99.05]}
              - {label: [FDCT], values: [0.024, 0.026, 0.015, 88.17, 96.68, 99.35]}
              - {label: [TODE-Trans], values: [0.021, 0.022, 0.013, 90.31, 97.39, 99.69]}
              - {label: [HTMNet (ours)], values: [0.019, 0.021, 0.013, 91.26, 97.53, 99.72]}
