"""Temporal SFS (paper §2.3): rigid alignment of coloured surface points across frames.

Pure math on plain arrays. ``align_pair`` estimates ``M`` with ``X_t2 = M X_t1``; ``align_sequence``
gives poses ``X_t = M_t X_ref``. See docs/aligner.md.
"""

from .error import CSPSet, ErrorOptions, FrameImages, as_csps, two_way_error, two_way_residuals
from .lm import AlignInfo, align_pair
from .sequence import STRATEGIES, align_sequence

__all__ = [
    "STRATEGIES",
    "AlignInfo",
    "CSPSet",
    "ErrorOptions",
    "FrameImages",
    "align_pair",
    "align_sequence",
    "as_csps",
    "two_way_error",
    "two_way_residuals",
]
