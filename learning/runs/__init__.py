"""Training runs: experiment files, checkpoints, seeds, held-out evaluation, provenance and logs."""
