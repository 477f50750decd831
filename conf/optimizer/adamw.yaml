# AdamW, lr 1e-3 (paper Sec. IV-B). Built with the model's parameters by the LightningModule.
_target_: torch.optim.AdamW
_partial_: true
lr: 1.0e-3
weight_decay: 0.01
