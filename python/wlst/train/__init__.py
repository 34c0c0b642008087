"""Training utilities: atomic checkpoints, distributed (torchrun/DDP) helpers, frozen batch norms."""
