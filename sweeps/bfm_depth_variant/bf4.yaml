# @package _global_
# BFM-depth ablation: 4 blocks stacked at the bottleneck (BF).
defaults:
  - override /fusion: bottleneck
bfm:
  depth: 4
