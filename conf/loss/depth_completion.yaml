# Paper eq. 9: L = L_mse + alpha * L_smooth on the object mask, plus outside_weight x the same
# terms over all valid pixels (the reduced weight of the paper's "Limits" section; TDCNet 0.01).
_target_: htmnet.train.losses.DepthCompletionLoss
alpha: 0.1            # TODE/TDCNet 0.1, TransCG 0.001; the paper does not give it
outside_weight: 0.01
