# Baseline: the raw sensor depth, unchanged.
_target_: htmnet.models.RawDepthBaseline
