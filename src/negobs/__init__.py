"""negobs: negative-obstacle detection, localisation and assessment for wheelchairs."""

__version__ = "0.1.0"
