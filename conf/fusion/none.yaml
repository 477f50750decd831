# No fusion module: the two branches are added element-wise at all four stages (TDCNet).
_target_: htmnet.models.AdditionFusion
channels: ${encoder.channels}
