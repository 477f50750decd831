# The default job's model: HTMNet (the paper's network, model=htmnet) inside a scale-free
# residual completion that returns the sensor's reading wherever the completion agrees with it
# (htmnet.models.SensorMergeNet; the README's "what the default model does").
_target_: htmnet.models.SensorMergeNet
net:
  _target_: htmnet.models.HTMNet
  encoder: ${encoder}
  fusion: ${fusion}
  decoder: ${decoder}
tolerance_m: 0.01     # a reading is kept where |completion - reading| <= tolerance_m + tolerance_rel * reading
tolerance_rel: 0.01
