"""negobs.localize."""
