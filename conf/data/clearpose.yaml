# ClearPose (Chen et al., ECCV 2022): ~350k real RealSense L515 frames of 63 transparent objects,
# the lineage's common cross-dataset test set. Not downloadable here: get it from
# github.com/opipari/ClearPose and pass the folder holding set1/ ... set9/,
#   python train.py experiment=clearpose data.root=/path/to/clearpose
#   python eval.py data=clearpose data.root=/path/to/clearpose data.split=new-background ckpt_path=CKPT
_target_: htmnet.data.clearpose.ClearPoseDataModule
root: ???
# test split: test (all six test categories) or one of heavy-occlusion, new-background,
# opaque-objects, translucent-cover, non-planar, filled-liquid (or train)
split: test
val_split: new-background
# label ids of opaque objects (sets 8-9 hold opaque YCB / HOPE objects), left out of the object
# mask; every other non-zero label id is a transparent object
opaque_ids: []
# working size (H, W); ClearPose frames are 640x480, the paper's size 320x240 keeps the aspect
image_size: [240, 320]
# valid depth range in metres, readings outside become 0 (depth PNGs / factor_depth of metadata.mat)
depth_min: 0.0
depth_max: 10.0
# TransCG's train-time augmentation on the train split
augment: true
# skip frames with a missing / corrupt file (with a warning) instead of stopping
skip_corrupt: false
batch_size: 8
num_workers: 4
pin_memory: false
