"""Training: the LightningModule, the loss (eq. 7-9), the metrics, callbacks and checkpoints."""
