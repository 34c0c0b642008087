"""Training utilities: atomic checkpoints, distributed (torchrun/DDP) helpers, training loops."""
