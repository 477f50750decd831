# @package _global_
# The default job: HTMNet on the built-in synthetic scenes (data=synthetic: 400 training scenes at
# 96x128) for 8 epochs, the lr decayed x0.1 after epochs 5 and 7; sized to finish within 15 minutes
# on a 2-core CPU (the README gives the measured time and figures). The paper presets are
# experiment=transcg | cleargrasp | std.
task_name: train
trainer:
  max_epochs: 8
scheduler:
  milestones: [5, 7]
