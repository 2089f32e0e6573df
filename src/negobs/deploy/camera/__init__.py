"""The camera model: intrinsics, distortion, deprojection, depth frames and recordings.

A foundation layer: localize, geometry and the hazard map all stand on it.
"""
