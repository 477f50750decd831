# Multi-process data parallel (Lightning DDP): NCCL on GPUs, gloo on the CPU.
# On the CPU: trainer=ddp trainer.accelerator=cpu trainer.devices=2. Inside a multirun use the
# submitit launcher (one job per sweep point) rather than DDP re-launching the local sweep.
defaults:
  - default
strategy: ddp
devices: 2
sync_batchnorm: true
use_distributed_sampler: true
