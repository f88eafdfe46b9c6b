"""Plausibility checks that artifacts use in ``check()``: warnings, never errors, so that a run
goes on and ``kinehull review`` shows what looks wrong."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: A frame whose amount differs from the median of its sequence by more than this factor is named.
JUMP_FACTOR = 3.0


def jumps(amounts: Sequence[float], frame_names: Sequence[str], what: str) -> list[str]:
    """Warnings for frames with none of ``what`` or ``JUMP_FACTOR`` times more or less than the
    sequence's median (an inverted or broken silhouette shows as such a jump).

    amounts: (F,) non-negative per-frame amounts (points, litres).
    """
    a = np.asarray(amounts, dtype=np.float64)
    frame_names = list(frame_names)
    out = []
    empty = [frame_names[int(k)] for k in np.flatnonzero(a == 0)]
    if empty:
        out.append(f"no {what} in frame(s) {', '.join(empty[:5])}" + (" ..." if len(empty) > 5 else ""))
    if len(a) >= 3:
        median = float(np.median(a))
        if median > 0:
            odd = [int(k) for k in np.flatnonzero(a > 0) if not 1 / JUMP_FACTOR <= a[k] / median <= JUMP_FACTOR]
            if odd:
                shown = ", ".join(f"{frame_names[k]} ({a[k]:.4g})" for k in odd[:5])
                out.append(f"{what} jump against the median of {median:.4g} per frame in frame(s) {shown}")
    return out
