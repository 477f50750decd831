# STD (Dai et al. 2022, with DREDS): real RealSense D415 frames of specular, transparent and diffuse
# objects. Not downloadable here: get it from github.com/PKU-EPIC/DREDS and pass the folder holding
# STD-CatKnown/ and STD-CatNovel/,
#   python train.py data=std data.root=/path/to/STD
_target_: htmnet.data.std.STDDataModule
root: ???
# which STD-CatKnown scene folders train and which test: a glob pattern on the folder names or a
# list of names (STD has no official list; default: train_* folders train, test_* folders test)
catknown_train_scenes: "train_*"
catknown_test_scenes: "test_*"
# materials whose instances form the object mask (metrics, full-weight loss): any of transparent,
# specular, diffuse; all by default, as the paper trains on all categories
materials: [transparent, specular, diffuse]
# splits for validation and test: catknown-test or catnovel-test (the paper reports both:
# data.split=catnovel-test for the second)
val_split: catknown-test
split: catknown-test
# working size (H, W); paper: 320x240
image_size: [240, 320]
# valid depth range in metres, readings outside become 0 (STD gives none; 0 - 10 as TransCG's
# configs for other datasets)
depth_min: 0.0
depth_max: 10.0
# TransCG's train-time augmentation on the train split
augment: true
# skip frames with a missing / corrupt file (with a warning) instead of stopping
skip_corrupt: false
batch_size: 8
num_workers: 4
pin_memory: false
