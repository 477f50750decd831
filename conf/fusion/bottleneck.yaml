# The paper's choice: addition at stages 1-3, a stack of bfm.depth Transformer-Mamba blocks
# (the Bottleneck Fusion Module, eq. 3-6) at stage 4 (paper: 2, 4 or 6; 4 is its best). bfm.depth
# is the number of blocks in the network in fusion=layerwise too. Block settings: the bfm node.
_target_: htmnet.models.BottleneckFusion
channels: ${encoder.channels}
num_blocks: ${bfm.depth}
block: ${bfm.block}
