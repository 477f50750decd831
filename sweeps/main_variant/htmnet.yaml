# @package _global_
# Main table row "HTMNet (ours)": dual-branch encoder, bottleneck fusion module, MSFM decoder.
defaults:
  - override /model: htmnet
  - override /fusion: bottleneck
  - override /decoder: msfm
