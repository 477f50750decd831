# Primary config of `python train.py`. Every group below is a folder of conf/; pick an option with
# `GROUP=OPTION` and change a value with `KEY=VALUE` (`python train.py --cfg job` prints the result).
defaults:
  - _self_
  - data: synthetic
  - model: htmnet
  - encoder: dual_branch
  - fusion: bottleneck
  - decoder: msfm
  - loss: depth_completion
  - optimizer: adamw
  - scheduler: multistep
  - trainer: default
  - logger: csv
  - callbacks: default
  - hydra: default
  # paper settings per dataset: experiment=transcg | cleargrasp | std
  - experiment: synthetic
  # one file per table of the paper, in sweeps/: --multirun sweep=fusion | bfm_depth | modules | main
  - sweep: null
  # debug=smoke: a tiny, complete run (real checkpoints and metrics) in well under a minute
  - debug: null

task_name: train
# one process per run / sweep folder: a second train.py or eval.py into a folder another one works
# in is refused at once (htmnet.app.run_folder_lock; the lock file is <folder>/.htmnet.lock)
hydra:
  callbacks:
    folder_lock:
      _target_: htmnet.app.run_folder_lock.RunFolderLock
seed: 42
# CPU threads of torch's kernels (null: torch's default, one per core). On a machine other jobs
# share, threads=1 avoids OpenMP threads waiting on each other; results per seed are identical
# for one thread count on one machine, not across thread counts.
threads: null
# the network and its input images in channels-last memory format (NHWC) for training and
# evaluation: the CPU's and cuDNN's convolutions run faster so (README, Speed levers); false: NCHW.
# The results per seed stay identical on one machine, not across the two formats
channels_last: true
# keep the memory of freed large tensors in the heap for reuse instead of returning it to the system
# (glibc's malloc settings, htmnet.perf.allocator; process-wide): fresh pages cost a fault each
reuse_freed_memory: true
# resume a killed run: ckpt_path=outputs/train/<run>/checkpoints/last.ckpt
ckpt_path: null
# fine-tune: a new run whose network starts from these weights (a .ckpt, a packed .safetensors, or
# pretrained: the model that ships with htmnet) instead of a random initialisation; the network
# config must be the checkpoint's (same model / encoder / fusion / decoder / bfm settings)
init_from: null
# evaluate the test split after fitting (best checkpoint by val/rmse) and write metrics.json
test_after_fit: true
# resume a killed sweep: its command again plus sweep.resume=<its sweep folder>. Jobs whose
# status.json says COMPLETED are skipped, unfinished ones resume from their last.ckpt, failed
# ones start again (their earlier files moved to failed-<n>/); the tables are re-rendered.
sweep:
  resume: null

# Settings of the Transformer-Mamba fusion block (paper eq. 4-6), shared by fusion=bottleneck
# and fusion=layerwise. depth = number of blocks in the network (the fusions' num_blocks): stacked
# at the bottleneck (paper: 2, 4 or 6) or spread over the stages deepest-first (layerwise: 4 = one
# per stage). `block` is the factory both fusions call at each block's width
# (htmnet.models.bfm.transmamba_block as a partial): the settings above, wired into it once here;
# set them by their own keys (bfm.head_dim=12), not under `block`.
bfm:
  depth: 4
  head_dim: 24        # width of one attention head; a block of width C has C / head_dim heads
  mlp_ratio: 4.0
  d_state: 16         # Mamba state size N
  d_conv: 4           # Mamba causal depthwise conv kernel
  expand: 2           # Mamba expansion E
  mamba_residual: false   # eq. 5 has no residual around the Mamba step; true adds X + Mamba(X)
  dropout: 0.0
  block:
    _target_: htmnet.models.bfm.transmamba_block
    _partial_: true
    head_dim: ${..head_dim}
    mlp_ratio: ${..mlp_ratio}
    d_state: ${..d_state}
    d_conv: ${..d_conv}
    expand: ${..expand}
    mamba_residual: ${..mamba_residual}
    dropout: ${..dropout}

# Which pixels the six metrics use: tdcnet (resize to 256x144, the lineage HTMNet builds on) or
# transcg (official TransCG code, at the working size). See htmnet.train.metrics.DepthMetrics.
metrics:
  protocol: tdcnet
  depth_min: ${data.depth_min}
  depth_max: ${data.depth_max}

# Size and speed of the trained network, written as bench.json after the test (the fusion
# table's Param and Throughput columns; `python bench.py` measures the same on its own).
bench:
  enabled: false
  image_size: [240, 320]
  batch_size: 8
  warmup: 3
  repeats: 10
  device: auto        # auto | cpu | cuda
  precision: 32-true  # 32-true | bf16-mixed (autocast), as trainer.precision
  compile: false      # torch.compile (off by default: ~150 s to compile BF-4 on this CPU)
  freeze: false       # with compile: inductor's freezing for the inference timing (weights folded and pre-packed)
  # the fastest fp32 settings measured on the CPU (README, Speed levers): channels_last + fold_bn + fused_attention
  channels_last: true
  fold_bn: true       # batch norms folded into their convolutions (inference timing only)
  fused_attention: true  # Swin's window attention through F.scaled_dot_product_attention (htmnet.perf.window_attention)
  reuse_freed_memory: true  # freed large tensors' memory kept in the heap (htmnet.perf.allocator; process-wide)
  train_step: true    # also time one optimisation step
  scan_backend: auto  # auto | parallel | reference | cuda: the Mamba scan (parallel = pure PyTorch even where mamba_ssm imports)
  levers: false       # true: one row per speed lever (channels_last, compile, bf16, ...), or a list of rows; bench.json keeps the fastest

paths:
  root_dir: ${hydra:runtime.cwd}
  output_dir: ${hydra:runtime.output_dir}
