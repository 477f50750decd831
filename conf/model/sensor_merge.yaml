# The default job's model: HTMNet (the paper's network, model=htmnet) inside a scale-free
# residual completion blended with the sensor's reading by a learned per-pixel trust
# (htmnet.models.SensorMergeNet; the README's "What the default model does").
_target_: htmnet.models.SensorMergeNet
net:
  _target_: htmnet.models.HTMNet
  encoder: ${encoder}
  fusion: ${fusion}
  decoder: ${decoder}
feature_layer: decoder.head.3             # the trust head reads the input of HTMNet's last convolution
feature_channels: ${decoder.up_channels.3}
# a second head predicts where the transparent / reflective objects are and gates the trust by it:
# off the objects the reading is kept as it is (SensorMergeNet's point 4; loss.object_weight trains it)
object_gate: true
# how the output merges reading and completion outside training (SensorMergeNet's point 5): blend,
# the expected depth (t * reading + (1 - t) * completion), or select, the reading where t > 0.5 and
# the completion elsewhere (predict.py / eval.py native=true merge= override it for any checkpoint)
merge: blend
# outside training, the readings farther than far_ratio times the frame's lower quartile reading are
# returned as they are and the network does not see them (SensorMergeNet's point 6): the built-in
# scenes hold 99.9% of their readings within 4.1 times it (scripts/scene_depth_ratios.py), so a room
# at 3-6 m behind a table at 0.6 m is beyond anything they trained; null feeds every reading
far_ratio: 4.0
