"""kinehull: shape-from-silhouette of articulated objects, as a plugin pipeline framework."""

__version__ = "0.1.0"
