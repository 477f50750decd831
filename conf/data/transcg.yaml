# TransCG (Fang et al. 2022): 57,715 real RGB-D frames, 130 scenes, RealSense D435 + L515.
# Not downloadable here: get it from graspnet.net/transcg and pass its folder,
#   python train.py data=transcg data.root=/path/to/transcg
# (the folder holding metadata.json, camera_intrinsics/ and scene1/ ... scene130/).
_target_: htmnet.data.transcg.TransCGDataModule
root: ???
# cameras whose frames are used: D435 (depth PNG / 1000) and / or L515 (depth PNG / 4000)
cameras: [D435, L515]
# working size (H, W); paper: 320x240
image_size: [240, 320]
# valid depth range in metres, readings outside become 0 (raw input and ground truth). 0.0 - 10.0
# is TDCNet's configs/train_transcg_val_transcg.yaml (and TODE's, and TransCG's own 320x240
# configs), so metrics.protocol=tdcnet is TDCNet's protocol on TransCG. The narrower range of
# TransCG's early default config: data.depth_min=0.3 data.depth_max=1.5
depth_min: 0.0
depth_max: 10.0
# official train-time augmentation on the train split: HLS jitter + noise / blur (p 0.8), flips (p 0.5)
augment: true
# true: object mask everywhere (TDCNet / TODE hard-code scene_type "cluttered" in datasets/transcg.py);
# false: isolated scenes train on every valid pixel (official TransCG loader)
treat_all_cluttered: true
# skip frames with a missing / corrupt file (with a warning) instead of stopping
skip_corrupt: false
# TransCG has no validation split: validate on "test" (default) or "train"
val_split: test
batch_size: 8
num_workers: 4
pin_memory: false
