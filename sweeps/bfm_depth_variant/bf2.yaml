# @package _global_
# BFM-depth ablation: 2 blocks stacked at the bottleneck (BF).
defaults:
  - override /fusion: bottleneck
bfm:
  depth: 2
