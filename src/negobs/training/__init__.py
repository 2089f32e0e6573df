"""negobs.training."""
