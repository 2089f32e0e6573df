"""What the wheelchair runs (the base install): runtime, camera, geometry, localize, ride."""
