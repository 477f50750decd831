# Layer-wise fusion (ablation): Transformer-Mamba blocks at every stage, on that stage's width.
# blocks_per_stage is an int or a list of four (default one block per stage, as the paper's
# LWF). bfm.depth is the bottleneck stack's length and is not used here; the other bfm settings
# are (bfm.head_dim: every block has width / head_dim heads, as in the bottleneck).
_target_: htmnet.models.LayerwiseFusion
channels: ${encoder.channels}
blocks_per_stage: 1
head_dim: ${bfm.head_dim}
mlp_ratio: ${bfm.mlp_ratio}
d_state: ${bfm.d_state}
d_conv: ${bfm.d_conv}
expand: ${bfm.expand}
mamba_residual: ${bfm.mamba_residual}
dropout: ${bfm.dropout}
