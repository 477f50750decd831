# Primary config of `python predict.py`: complete the depth of camera frames with a trained
# checkpoint. rgb / depth / mask / gt are each one file, or a folder or glob of frames paired by
# frame number (the first run of digits in the file name). See the README ("Using a trained model").
defaults:
  - hydra: default
  - camera: null       # camera=realsense: a live RealSense camera (conf/camera/realsense.yaml)
  - override hydra/job_logging: stdout
  - _self_

task_name: predict
ckpt_path: null        # a .ckpt written by train.py (its stored config rebuilds the network); null: the shipped pretrained model
rgb: null              # RGB image(s): .png / .jpg
depth: null            # raw depth: uint16 .png (value / depth_scale), or .exr / .npy in metres
mask: null             # optional object mask(s) .png, for networks that use one
gt: null               # optional ground-truth depth: adds it and |d-d*|/d* to the panel
depth_scale: 1000.0    # depth / gt PNG units per metre (1000: millimetres; TransCG L515: 4000)
# Point clouds (<stem>.ply) are written only with intrinsics: [fx,fy,cx,cy] in pixels, a
# ClearGrasp camera_intrinsics.yaml (rescaled from its xres/yres to the frame) or a 3x3 .npy.
intrinsics: null
intrinsics_size: null  # [H, W] the intrinsics belong to, when not the frame's own (e.g. TransCG .npy: [720, 1280])
image_size: null       # [H, W] to run the network at; null = the checkpoint's data.image_size
device: cpu            # cpu | cuda | cuda:N | auto
batch_size: 1          # frames per forward pass
keep_valid: false      # true: the sensor's reading where it has one (outside the mask, when given), the network's elsewhere
# What is written per frame, any of: depth (<stem>_depth.png, uint16 mm), npy (<stem>_depth.npy,
# float32 m), trust (<stem>_trust.png, uint8: 255 = the reading trusted; networks with a trust),
# panel (<stem>_panel.png), ply (<stem>.ply, with intrinsics) and, for a stream, video
# (completed.mp4 of the panels). null: all of them for files, [depth,trust] for a stream (what
# each costs a frame: docs/camera-loop.md). E.g. outputs=[depth,npy,video].
outputs: null
backend: torch         # torch | onnxruntime (CPU: the same network through export.py's graph, checked against PyTorch at load)
merge: null            # blend | select: how reading and completion merge (null: the checkpoint's model.merge; SensorMergeNet point 5)

# A bad frame (unreadable, corrupt, wrong size, no valid depth) stops the run before anything is
# written (false), or is reported on one warning line and left out (true).
skip_bad: false

# A RealSense stream instead of files: camera=realsense (live) or recording=FILE (.db3 / .bag).
# Depth units, alignment to colour and the colour intrinsics (.ply) come from the device; mask=
# is then one mask for every frame. Outputs: per frame as above, and frames.csv. Capture, network
# and writing run at once (docs/camera-loop.md).
recording: null        # a RealSense recording: .db3 (librealsense 2.59's recorder) or .bag (older versions)
skip_frames: null      # frames dropped at the start (auto-exposure settling); null = 30 from a camera, 0 from a recording
every: 1               # complete one frame in every N
max_frames: null       # stop after this many completed frames
duration: null         # stop after this many seconds of the stream
queue_size: 2          # frames waiting between capture, network and writing at most (back-pressure); 0 = one stage after the other
out_dir: outputs/predict/${now:%Y-%m-%d_%H-%M-%S}
# an out_dir that already holds files is refused (its frames would be overwritten or mixed with
# this run's); true: write into it anyway, replacing the files of the same names
overwrite: false

# Nothing but the predictions is written: no .hydra/ folder and no log file (logs go to the
# console), and out_dir is created only once every input has been checked.
hydra:
  run:
    dir: .
  output_subdir: null
