# @package _global_
# The long recipe on the built-in scenes: the default job (experiment=synthetic: model=sensor_merge,
# 96x128, batch 8, 4 epochs, lr x0.1 after epochs 2 and 3) on 16x the training scenes, 5,120, so
# 2,560 optimisation steps where the default job takes 160: every step sees fresh scenes, and the
# schedule keeps its shape. About 2.3 hours of fp32 on a 2-core AVX2 CPU at 3.3 s a step (the
# scaling study, docs/scaling.md, measures what the steps buy on the shared real frames).
#   python train.py experiment=synthetic_long
# The generator keeps up: one process makes 93 scenes per CPU-second at 96x128 (scripts/bench_synthetic.py;
# the default job's scenes with small labware, up to 10 objects, are 7% slower than the earlier ones, measured
# side by side), a CPU step needs 8 scenes per 3.3 s, so generating them in the training process
# (num_workers=0 on a CPU) costs about 3% of the step.
# On a GPU the same recipe (accelerator=auto picks it; bf16 autocast where the GPU computes it, see
# trainer.precision in experiment=synthetic) would use
#   data.num_workers=8 data.batch_size=32 data.num_train=20480
# eight generator workers (at 93 scenes per CPU-second each, about 700 scenes/s: a batch of 32
# every 0.05 s), a batch of 32 and 4x the scenes for the same 2,560 steps; then data.image_size=[192,256]
# where the budget allows (the scenes are rendered at that size; a worker makes about a quarter as many).
# These GPU settings are not yet measured on a GPU (no GPU step time or learning-rate retune here).
# Its scenes add the room around the table (a side wall, a far range limit, stereo speckle on surfaces
# seen edge-on; docs/real-frames-round3.md, section 8): without them a longer run's object head learns to
# fire on real backgrounds (plain walls, the unread room), which the 15-minute job's does not yet.
# Its checkpoints keep a robot's good readings with merge=select (predict.py merge=select; measured at
# 640 steps: 98.8-99.9% of the shared real frames' readings off the objects within 1 cm, 74.5-94.3% blended).
defaults:
  - synthetic
task_name: train
data:
  num_train: 5120
  side_wall_prob: 0.5
  range_limit_prob: 0.3
  oblique_dropout: [0.0, 0.5]
