format: 1
dtype: float16
source:
  checkpoint: epoch000-rmse0.0711.ckpt
  global_step: 160
  epoch: 0
hyper_parameters:
  metrics_protocol: tdcnet
  depth_min: 0.1
  depth_max: 6.0
  channels_last: true
config:
  task_name: train
  seed: 42
  threads: null
  channels_last: true
  reuse_freed_memory: true
  test_after_fit: true
  sweep:
    resume: null
  bfm:
    depth: 4
    head_dim: 24
    mlp_ratio: 4.0
    d_state: 16
    d_conv: 4
    expand: 2
    mamba_residual: false
    dropout: 0.0
    block:
      _target_: htmnet.models.bfm.transmamba_block
      _partial_: true
      head_dim: 24
      mlp_ratio: 4.0
      d_state: 16
      d_conv: 4
      expand: 2
      mamba_residual: false
      dropout: 0.0
  metrics:
    protocol: tdcnet
    depth_min: 0.1
    depth_max: 6.0
  bench:
    enabled: false
    image_size:
    - 240
    - 320
    batch_size: 8
    warmup: 3
    repeats: 10
    device: auto
    precision: 32-true
    compile: false
    freeze: false
    channels_last: true
    fold_bn: true
    fused_attention: true
    reuse_freed_memory: true
    train_step: true
    scan_backend: auto
    levers: false
  data:
    _target_: htmnet.data.synthetic.SyntheticDataModule
    image_size:
    - 96
    - 128
    aspect: keep
    num_train: 1280
    num_val: 64
    num_test: 128
    seed: 0
    depth_min: 0.1
    depth_max: 6.0
    batch_size: 8
    num_workers: 0
    pin_memory: false
    colour_renderer: pathtraced
    samples_per_pixel: 16
    colour_cache: ~/.cache/htmnet/pathtraced
    pathtraced_share: 0.5
    min_objects: 1
    max_objects: 10
    transparent_prob: 0.5
    specular_prob: 0.2
    shapes:
    - box
    - cylinder
    - sphere
    - cone
    - lathe
    shape_weights:
    - 1
    - 1
    - 1
    - 1
    - 6
    camera_distance:
    - 0.4
    - 1.4
    camera_tilt_deg:
    - 10.0
    - 50.0
    depth_noise_mm:
    - 1.5
    - 5.0
    hole_blobs: 2.0
    lidar_prob: 0.3
    gt_from_readings: true
    mild_transparent_prob: 0.0
    lidar_backscatter:
    - 0.0001
    - 0.3
    lathe_kinds:
    - bottle
    - wine_glass
    - tumbler
    - flask
    - bowl
    - jar
    - dish
    - tube
    lying_prob: 0.7
    side_wall_prob: 0.5
    range_limit_prob: 0.3
    range_limit_m:
    - 0.8
    - 2.5
    oblique_dropout:
    - 0.0
    - 0.5
    oblique_dropout_grain: 1
    glare_prob: 0.0
    glare_washout:
    - 0.0
    - 0.0
    glass_distortion:
    - 0.03
    - 0.08
    glass_light_rims_prob: 0.0
    glazed_prob: 0.5
    table_albedo_scale:
    - 0.1
    - 1.0
  model:
    _target_: htmnet.models.SensorMergeNet
    net:
      _target_: htmnet.models.HTMNet
      encoder:
        _target_: htmnet.models.DualBranchEncoder
        img_size:
        - 96
        - 128
        channels:
        - 24
        - 48
        - 96
        - 192
        swin_depths:
        - 2
        - 2
        - 6
        - 2
        swin_num_heads:
        - 3
        - 6
        - 12
        - 24
        window_size: 7
        mlp_ratio: 4.0
        drop_path_rate: 0.1
      fusion:
        _target_: htmnet.models.BottleneckFusion
        channels:
        - 24
        - 48
        - 96
        - 192
        num_blocks: 4
        block:
          _target_: htmnet.models.bfm.transmamba_block
          _partial_: true
          head_dim: 24
          mlp_ratio: 4.0
          d_state: 16
          d_conv: 4
          expand: 2
          mamba_residual: false
          dropout: 0.0
      decoder:
        _target_: htmnet.models.FusionDecoder
        encoder_channels:
        - 24
        - 48
        - 96
        - 192
        up_channels:
        - 128
        - 128
        - 128
        - 64
        use_msfm: true
        msfm_reduction: 8
        output_init_depth: 1.0
        tdcnet_bn_eps: false
    feature_layer: decoder.head.3
    feature_channels: 64
    object_gate: true
    merge: select
  encoder:
    _target_: htmnet.models.DualBranchEncoder
    img_size:
    - 96
    - 128
    channels:
    - 24
    - 48
    - 96
    - 192
    swin_depths:
    - 2
    - 2
    - 6
    - 2
    swin_num_heads:
    - 3
    - 6
    - 12
    - 24
    window_size: 7
    mlp_ratio: 4.0
    drop_path_rate: 0.1
  fusion:
    _target_: htmnet.models.BottleneckFusion
    channels:
    - 24
    - 48
    - 96
    - 192
    num_blocks: 4
    block:
      _target_: htmnet.models.bfm.transmamba_block
      _partial_: true
      head_dim: 24
      mlp_ratio: 4.0
      d_state: 16
      d_conv: 4
      expand: 2
      mamba_residual: false
      dropout: 0.0
  decoder:
    _target_: htmnet.models.FusionDecoder
    encoder_channels:
    - 24
    - 48
    - 96
    - 192
    up_channels:
    - 128
    - 128
    - 128
    - 64
    use_msfm: true
    msfm_reduction: 8
    output_init_depth: 1.0
    tdcnet_bn_eps: false
  loss:
    _target_: htmnet.train.losses.DepthCompletionLoss
    alpha: 0.1
    outside_weight: 0.2
    trust_weight: 0.05
    trust_tolerance: 0.01
    trust_rule: tolerance
    completion_weight: 1.0
    completion_outside_weight: 10
    completion_outline_weight: 2
    outline_px: 4
    object_weight: 0.05
  optimizer:
    _target_: torch.optim.AdamW
    _partial_: true
    lr: 5.0e-05
    weight_decay: 0.01
  scheduler:
    _target_: torch.optim.lr_scheduler.MultiStepLR
    _partial_: true
    milestones:
    - 2
    - 3
    gamma: 0.1
  trainer:
    _target_: lightning.pytorch.Trainer
    accelerator: auto
    devices: 1
    precision: bf16-mixed
    max_epochs: 4
    log_every_n_steps: 10
    check_val_every_n_epoch: 1
    gradient_clip_val: null
    deterministic: false
    benchmark: false
    fast_dev_run: false
    limit_train_batches: null
    limit_val_batches: null
    limit_test_batches: null
    num_sanity_val_steps: 2
inference:
  image_size:
  - 128
  - 171
