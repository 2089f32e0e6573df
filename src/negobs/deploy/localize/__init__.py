"""negobs.deploy.localize."""
