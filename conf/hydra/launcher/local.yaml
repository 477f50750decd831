# Hydra's basic launcher, the default: the sweep's jobs run one after another in this process.
# Nothing to set; `hydra/launcher=local` only makes the choice explicit (e.g. to undo an
# experiment file that picked another launcher). One device: pick it with trainer=gpu / cpu.
#   python train.py --multirun sweep=fusion seed=1,2,3
defaults:
  - basic
