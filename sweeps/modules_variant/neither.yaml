# @package _global_
# Modules ablation, row 1: neither MSFM nor BFM (plain up path, branches added at every stage).
defaults:
  - override /decoder: plain
  - override /fusion: none
