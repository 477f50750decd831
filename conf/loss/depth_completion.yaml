# Paper eq. 9: L = L_mse + alpha * L_smooth on the object mask, plus outside_weight x the same
# terms over all valid pixels (the reduced weight of the paper's "Limits" section; TDCNet 0.01).
_target_: htmnet.train.losses.DepthCompletionLoss
alpha: 0.1            # TODE/TDCNet 0.1, TransCG 0.001; the paper does not give it
outside_weight: 0.01
# A network that blends the reading back by a learned trust (model=sensor_merge) also gets a
# binary cross-entropy of that trust against t* = 1 where the reading is within the sensor's noise
# of the ground truth, 0 where it is wrong (htmnet.train.losses.trust_target); model=htmnet has none.
trust_weight: 0.05
trust_tolerance: 0.01 # metres at 1 m, grows with depth squared (about 2 sigma of a D4xx's noise)
# tolerance: t* as above; nearer: also 1 where a wrong reading lies nearer the ground truth than the
# completion (the readings a select merge should keep; htmnet.train.losses.nearer_than_completion)
trust_rule: tolerance
# ... and its completion before the blend is scored on the object pixels with a reading, where the
# blend shows it only in proportion to 1 - t (so it learns to correct glass read behind its surface)
completion_weight: 1.0
# ... and off the objects where there is a reading: the blend returns the reading there, so nothing
# else trains the completion (htmnet.train.losses.DepthCompletionLoss)
completion_outside_weight: 0.0
# ... and, a mean of its own, within outline_px (at the working size) of an object: where a completion
# blurred across the outline lies at the object's depth and a gate firing past the outline hands it good readings
completion_outline_weight: 0.0
outline_px: 4
# ... and its object gate (model=sensor_merge's object_gate) a binary cross-entropy against the object mask
object_weight: 0.05
