# @package _global_
# Main table row "TDCNet-like (no fusion)": HTMNet's encoder and MSFM decoder, the two branches
# added element-wise at all four stages (TDCNet's encoder design), no bottleneck fusion module.
defaults:
  - override /model: htmnet
  - override /fusion: none
  - override /decoder: msfm
