"""Coloured surface points (CSPs) from bounding edges of the image-based visual hull (paper §2.1-§2.2).

Plain arrays; numpy/scipy/cv2 for the set-up and compiled numba loops (``ray_kernel``, ``kernels``) for the
per-ray and per-point work; imports only ``kinehull.geometry`` and ``kinehull_plugins.hull``.
"""

from kinehull_plugins.csp.bounding_edges import BoundingEdges, bounding_edges, bounding_edges_reference
from kinehull_plugins.csp.contours import BoundarySamples, contour_neighbours, sample_boundaries, sample_contours
from kinehull_plugins.csp.surface_points import CSPArrays, csps_from_edges, extract_csps, visibility
from kinehull_plugins.csp.voxel_surface import extract_voxel_surface_points

__all__ = [
    "BoundarySamples",
    "BoundingEdges",
    "CSPArrays",
    "bounding_edges",
    "bounding_edges_reference",
    "contour_neighbours",
    "csps_from_edges",
    "extract_csps",
    "extract_voxel_surface_points",
    "sample_boundaries",
    "sample_contours",
    "visibility",
]
