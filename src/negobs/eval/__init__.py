"""negobs.eval."""
