"""negobs.runtime."""
