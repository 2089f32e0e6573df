"""negobs.deploy.geometry."""
