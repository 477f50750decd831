# @package _global_
# BFM-depth ablation, reference row: no fusion block (branches added at every stage).
defaults:
  - override /fusion: none
