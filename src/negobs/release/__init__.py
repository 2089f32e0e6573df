"""negobs.release."""
