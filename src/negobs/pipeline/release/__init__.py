"""negobs.pipeline.release."""
