# Primary config of `python export.py`: a checkpoint's network as ONNX (inputs rgb (B,3,H,W) in
# [0,1] and depth (B,1,H,W) metres, output depth_completed (B,1,H,W) metres), then a parity check
# of onnxruntime against PyTorch on one frame. See the README ("Using a trained model").
defaults:
  - hydra: default
  - override hydra/job_logging: stdout
  - _self_

task_name: export
ckpt_path: null     # a .ckpt written by train.py
output: null        # the .onnx file; null = the checkpoint's path with the suffix .onnx
height: null        # fixed input size; null = the checkpoint's data.image_size
width: null
dynamic: false      # true: free batch dimension B (H and W stay fixed: the Mamba scan's depth follows the token count)
optimize: true      # onnxscript's graph optimiser: a smaller, cleaner graph, but about 3x the export time

check:
  # The parity frame: rgb + depth files, or null for frame 80 of the shared ClearGrasp sample
  # (shared_data/cleargrasp-sample/real-val/d435/) when present, else a synthetic sample.
  rgb: null
  depth: null
  depth_scale: 1000.0   # units per metre of a depth PNG
  tolerance: 1e-3       # metres; a larger max |PyTorch - onnxruntime| removes the file and fails
  shared_data: ${oc.env:HTMNET_SHARED_DATA,${hydra:runtime.cwd}/../shared/data}

hydra:
  run:
    dir: .
  output_subdir: null
