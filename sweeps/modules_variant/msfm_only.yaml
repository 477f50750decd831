# @package _global_
# Modules ablation, row 2: MSFM decoder, no BFM (branches added at every stage).
defaults:
  - override /decoder: msfm
  - override /fusion: none
