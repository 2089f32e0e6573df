"""negobs.labels."""
