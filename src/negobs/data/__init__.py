"""negobs.data."""
