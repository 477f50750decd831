# @package _global_
# Constant learning rate: no scheduler.
scheduler: null
