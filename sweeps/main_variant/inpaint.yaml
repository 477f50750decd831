# @package _global_
# Main table row "OpenCV inpainting": holes and object pixels filled by cv2.inpaint (no parameters).
defaults:
  - override /model: inpaint
