# Primary config of `python bench.py`: the size and speed of the network that train.yaml's groups
# compose, or of a trained checkpoint's network (ckpt_path=CKPT), written as bench.json in the run
# folder (outputs/bench/<date_time>/). The measurement settings are train.yaml's `bench` node:
#   python bench.py fusion=layerwise
#   python bench.py ckpt_path=outputs/transcg/<run>/checkpoints/last.ckpt bench.device=cuda bench.precision=bf16-mixed
#   python bench.py --multirun fusion=none,bottleneck,layerwise bench.batch_size=1,8
defaults:
  - train
  # the paper's network (the fusion table's Param / Throughput columns), not the default job's wrapper
  - override model: htmnet
  - _self_

task_name: bench
# the network is built for the size it is measured at
data:
  image_size: ${bench.image_size}
