# @package _global_
# Main table row "Raw depth": the sensor depth as it is (no parameters, evaluated only).
defaults:
  - override /model: raw_depth
