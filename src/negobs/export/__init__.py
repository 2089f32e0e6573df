"""negobs.export."""
