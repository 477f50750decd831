# @package _global_
# The default job: HTMNet on the built-in synthetic scenes, sized to finish within 15 minutes on a
# 2-core CPU (see the README for the measured time and figures). The paper presets are
# experiment=transcg | cleargrasp | std.
task_name: train
trainer:
  max_epochs: 12
scheduler:
  milestones: [8, 11]
