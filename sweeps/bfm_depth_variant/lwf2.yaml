# @package _global_
# BFM-depth ablation: 2 blocks spread over the stages deepest-first (LWF).
defaults:
  - override /fusion: layerwise
bfm:
  depth: 2
