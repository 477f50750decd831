# @package _global_
# Paper ablation "Layer-wise fusion vs. bottleneck fusion" (LWF vs BF, with Param(M) and
# Throughput(img/s)), plus the no-fusion encoder (element-wise addition at all four stages).
#   python train.py sweep=fusion experiment=transcg data.root=/path/to/transcg seed=1,2,3
# Every job measures its network after the test (bench.json: parameters, throughput at
# bench.image_size); the table is written to the sweep folder as table.md and table.tex.
task_name: sweep_fusion
bench:
  enabled: true

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      fusion: layerwise,bottleneck,none
  callbacks:
    sweep_tables:
      _target_: htmnet.sweeps.callback.SweepTables
      sweep: fusion
      table:  # the table's layout and the paper's numbers (htmnet.sweeps.layout)
        title: Layer-wise fusion vs. bottleneck fusion
        row_key: fusion
        label_headers: [Model]
        columns: [rmse, rel, mae, delta_1.05, delta_1.10, delta_1.25, params_m, throughput]
        rows:  # row_key value: the network it builds (htmnet.models.variants) and its label cells, in the paper's order
          layerwise: {variant: lwf4, label: [LWF]}
          bottleneck: {variant: bf4, label: [BF]}
          none: {variant: no_fusion, label: [no fusion]}
        paper:  # per dataset (the jobs' data=); null: a cell the paper does not give
          transcg:
            caption: 'ablation table "Performance comparison of different fusion methods on TransCG dataset" (RTX 4090, 320x240); the no-fusion row is the MSFM-only row of the modules table, which gives no size or speed'
            rows:
              - {label: [LWF], values: [0.012, 0.018, 0.008, 92.51, 97.94, 99.85, 8.57, 230]}
              - {label: [BF], values: [0.012, 0.018, 0.008, 92.40, 98.17, 99.87, 11.31, 286]}
              - {label: [no fusion], values: [0.012, 0.018, 0.008, 92.35, 98.14, 99.89, null, null]}
