# @package _global_
# The default job: on the built-in synthetic scenes (data=synthetic: 320 training scenes at
# 96x128), HTMNet inside the sensor-merge output design (model=sensor_merge: scale-free residual
# completion that keeps the trustworthy readings; model=htmnet is the paper's network alone),
# 4 epochs, the lr decayed x0.1 after epochs 2 and 3; sized to finish within 15 minutes on a
# 2-core CPU without native bf16 (fp32: 9 min on an AVX2 EPYC; the README gives the measured
# times and figures). The paper presets are
# experiment=transcg | cleargrasp | std.
defaults:
  - override /model: sensor_merge
task_name: train
# the whole frame is trained at 0.2 beside the object mask (paper / TDCNet: 0.01): the merge keeps a
# reading only where the completion agrees with it, so the completion must learn the good readings
loss:
  outside_weight: 0.2
trainer:
  max_epochs: 4
  # bf16 autocast where the machine computes bf16 natively (a CPU with AMX or AVX512-BF16, a GPU
  # with bf16: 1.46x faster than fp32 on a 2-core AMX CPU, the same quality; README), fp32
  # elsewhere, where bf16 would be emulated and slower: htmnet.core.precision.fastest_precision
  precision: ${htmnet.fastest_precision:}
scheduler:
  milestones: [2, 3]
