"""Segmentation of surface points into rigid parts (paper §3.1-3.2): the per-point error under a
motion (Eq. 5-6), classification (Eq. 7) and the dominant-motion initialisation. Pure math on plain
arrays; ``plugin.py`` holds the stage. See docs/segmentation.md.
"""

from .classify import NEITHER, RULES, classify
from .dominant import (
    DOMINANT,
    OTHER,
    Thresholds,
    UnimodalError,
    dominant_split,
    error_thresholds,
    split_by_error,
    typical_outside_px,
)
from .point_error import motion_point_errors, part_point_errors, sequence_point_errors
from .truth import csp_true_labels

__all__ = [
    "DOMINANT",
    "NEITHER",
    "OTHER",
    "RULES",
    "Thresholds",
    "UnimodalError",
    "classify",
    "csp_true_labels",
    "dominant_split",
    "error_thresholds",
    "motion_point_errors",
    "part_point_errors",
    "sequence_point_errors",
    "split_by_error",
    "typical_outside_px",
]
