# Dual-branch encoder (paper Sec. III-A): Swin on RGB-D and a ResNet-18 layout on depth,
# widths 24/48/96/192 at strides 2/4/8/16 (sizes from TDCNet's released code).
_target_: htmnet.models.DualBranchEncoder
img_size: ${data.image_size}
channels: [24, 48, 96, 192]
swin_depths: [2, 2, 6, 2]
swin_num_heads: [3, 6, 12, 24]
window_size: 7
mlp_ratio: 4.0
drop_path_rate: 0.1
