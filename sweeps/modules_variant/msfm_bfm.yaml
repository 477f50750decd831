# @package _global_
# Modules ablation, row 3: MSFM decoder and the bottleneck fusion module (HTMNet).
defaults:
  - override /decoder: msfm
  - override /fusion: bottleneck
