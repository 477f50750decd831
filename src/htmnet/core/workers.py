"""How many DataLoader worker processes generate scenes on the fly on this machine."""
from __future__ import annotations

import torch


def generator_workers() -> int:
    """DataLoader workers for scenes generated on the fly (``data=synthetic``): 2 where a CUDA GPU
    trains, so that the generator keeps up with it; 0 on a CPU, whose training step already keeps
    every core busy: there worker processes only take cores from the step's threads (on a 2-core
    AVX2 machine, epochs of 50 fp32 steps took 2:54-3:05 min with the scenes generated in the
    main process, 3:02-3:13 with 2 workers)."""
    return 2 if torch.cuda.is_available() else 0
