# ClearGrasp (Sajjan et al. 2020): synthetic train objects; real (d415 / d435) and synthetic test / val.
# Not downloadable here: get it from sites.google.com/view/cleargrasp and pass the folder holding
# cleargrasp-dataset-train/ and cleargrasp-dataset-test-val/ (or cleargrasp-dataset-test-val itself
# for evaluation only),
#   python train.py data=cleargrasp data.root=/path/to/cleargrasp
_target_: htmnet.data.cleargrasp.ClearGraspDataModule
root: ???
# val_split: the validation split; split: the evaluation (test) split, one of real-test (d415 + d435), real-val (d435), synthetic-val, synthetic-test;
# the paper tests on real-test and real-val. Training always uses cleargrasp-dataset-train/.
val_split: real-val
split: real-test
# working size (H, W); paper: 320x240
image_size: [240, 320]
# valid depth range in metres, readings outside become 0 (TransCG's ClearGrasp configs: 0 - 10)
depth_min: 0.0
depth_max: 10.0
# TransCG's train-time augmentation on the synthetic train split
augment: true
# skip frames with a missing / corrupt file (with a warning) instead of stopping
skip_corrupt: false
batch_size: 8
num_workers: 4
pin_memory: false
