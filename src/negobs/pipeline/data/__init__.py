"""negobs.pipeline.data."""
