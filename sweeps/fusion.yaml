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
