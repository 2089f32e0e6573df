"""Synthetic data with exact ground truth: phone photos, RGB-D pothole scenes, depth scenes.

Nothing deployable (runtime, camera, localize, geometry) imports this package.
"""
