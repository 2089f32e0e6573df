"""negobs.geometry."""
