# Layer-wise fusion (ablation): Transformer-Mamba blocks at the stages, each on its stage's width.
# bfm.depth is the number of blocks in the network, as in fusion=bottleneck, spread over the
# stages deepest-first: 4 (default) = one per stage, the paper's LWF; 6 = two at stages 3 and 4,
# one at stages 1 and 2; 2 = one at stages 3 and 4, stages 1 and 2 add their branches.
# The block is the bottleneck's, from the bfm node (bfm.head_dim: C / head_dim heads).
_target_: htmnet.models.LayerwiseFusion
channels: ${encoder.channels}
num_blocks: ${bfm.depth}
block: ${bfm.block}
