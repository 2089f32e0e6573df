"""negobs.pipeline.evaluation."""
