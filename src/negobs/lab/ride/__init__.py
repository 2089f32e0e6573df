"""Ride evaluation: late STOPs, unsafe GO frames, false warnings."""
