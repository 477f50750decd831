# Built-in procedural tabletop RGB-D scenes (the default dataset): generated on the fly,
# deterministic per (seed, split, index), so no files are needed and splits never overlap.
_target_: htmnet.data.synthetic.SyntheticDataModule
image_size: [96, 128]     # (H, W) the scenes are ray-cast at
num_train: 400            # samples per split
num_val: 64
num_test: 128
seed: 0
depth_min: 0.3            # metres; depth outside the range becomes 0 (invalid)
depth_max: 1.5
batch_size: 8
num_workers: 2
pin_memory: false
# Scene options (htmnet.data.synthetic.SceneOptions)
min_objects: 1            # objects resting on the table per scene
max_objects: 6
transparent_prob: 0.5     # per-object material shares; the rest is diffuse. A scene with
specular_prob: 0.2        #   objects always holds at least one transparent or specular one.
shapes: [box, cylinder, sphere, cone]
camera_distance: [0.55, 1.0]   # metres from the camera to the table along the optical axis
camera_tilt_deg: [10.0, 40.0]  # angle between the optical axis and the table normal
depth_noise_mm: [1.0, 2.0]     # raw-depth noise sigma at 1 m (grows with depth squared)
hole_blobs: 2.0                # mean number of random hole blobs per raw depth map
