"""negobs.deploy.runtime."""
