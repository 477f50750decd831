# The same up path fed with the encoder features directly (ablation "without MSFM").
_target_: htmnet.models.FusionDecoder
encoder_channels: ${encoder.channels}
up_channels: [128, 128, 128, 64]
use_msfm: false
msfm_reduction: 8
output_init_depth: 1.0   # metres predicted everywhere before training (head bias)
# true: the up-sampling and head BNs use eps = their width (128 / 64), as TDCNet's BatchNorm2d(c, c)
tdcnet_bn_eps: false
