# Primary config of `python eval.py`: the test split of `data`, with the network of a checkpoint
# (ckpt_path=..., whose stored config rebuilds it) or a parameter-free baseline (model=inpaint,
# model=raw_depth). The groups are those of train.yaml.
defaults:
  - train
  - override logger: none
  - _self_

task_name: eval
callbacks:
  model_checkpoint: null
  last_checkpoint: null
  rng_state: null
  preemption: null
  learning_rate_monitor: null
  validation_images: null
# true: score real frames at their native resolution as predict.py completes them, with raw /
# inpaint / model rows per frame (htmnet.app.real_eval); writes real_frames.json
native: false
# where native=true runs the checkpoint: cpu | cuda | auto
device: cpu
# native=true: blend | select, how reading and completion merge (null: the checkpoint's model.merge)
merge: null
# native=true, a network with a trust: also the rows of its completion alone and of a perfect trust
# (best select: per pixel the reading or the completion, whichever is nearer the ground truth)
split: false
