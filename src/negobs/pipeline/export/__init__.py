"""negobs.pipeline.export."""
