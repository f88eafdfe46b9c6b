"""Temporal SFS (paper §2.3): rigid alignment of coloured surface points across frames.

Pure math on plain arrays. ``align_pair`` estimates ``M`` with ``X_t2 = M X_t1``; ``align_sequence``
gives poses ``X_t = M_t X_ref``. ``error_model`` is the reusable colour + silhouette error.
See docs/aligner.md.
"""

from .align import AlignInfo, AlignOptions, align_pair
from .csp_set import CSPSet, as_csps
from .error_model import ErrorOptions, FrameError, PointResiduals, color_weights, point_costs
from .frames import FrameImages
from .sequence import STRATEGIES, align_sequence
from .two_way import TwoWayProblem, two_way_error, two_way_residuals

__all__ = [
    "STRATEGIES",
    "AlignInfo",
    "AlignOptions",
    "CSPSet",
    "ErrorOptions",
    "FrameError",
    "FrameImages",
    "PointResiduals",
    "TwoWayProblem",
    "align_pair",
    "align_sequence",
    "as_csps",
    "color_weights",
    "point_costs",
    "two_way_error",
    "two_way_residuals",
]
