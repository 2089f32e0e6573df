"""negobs.pipeline.training."""
