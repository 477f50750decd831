# MultiStepLR as the lineage (TDCNet: milestones 20/30/35 of 40 epochs, gamma 0.1), stepped per epoch.
_target_: torch.optim.lr_scheduler.MultiStepLR
_partial_: true
milestones: [20, 30, 35]
gamma: 0.1
