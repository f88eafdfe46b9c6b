"""Rigid poses of a whole sequence from pairwise temporal-SFS alignments (paper §2.3).

Poses ``M_t`` (F, 4, 4) satisfy ``X_t = M_t X_ref``: they carry the object from its pose in the
reference frame to its pose in frame t; ``M_ref`` is the identity.

Strategies
----------
- ``"chain"``: align consecutive frames outwards from the reference (``t-1 -> t``), each initialised
  with the previous step's motion (constant velocity), and compose. Small motions, so a good basin
  for every pair, but errors accumulate along the chain.
- ``"to-reference"``: align every frame directly to the reference, initialised by extrapolating the
  poses found for its two neighbours nearer the reference (constant velocity). No accumulation and
  half the alignments, but every solve starts from an extrapolation and aligns a large motion, so
  colour visibility (transferred from the other frame) changes more.
- ``"chain+refine"`` (default): the chain, then every frame re-aligned to the reference starting
  from its chained pose. The chain supplies initialisations inside the basin, the refinement
  removes the drift; it costs about twice the alignments. Default because it is the safe choice:
  each refinement starts from a pose already within chain drift of the answer. On the smooth
  turntable of the benchmark "to-reference" is as accurate and ~2x faster (benchmarks/bench_aligner.py
  --sequence 6); pick it for steady motions.

Given initial poses (``init``; an EM loop re-aligning a part it aligned in its last iteration), every
strategy aligns each frame once, to the reference, starting from its initial pose.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from .align import DEFAULT_ALIGN, AlignInfo, AlignOptions, align_pair
from .csp_set import as_csps
from .frames import FrameImages

STRATEGIES = ("chain+refine", "chain", "to-reference")


def pair_order(F: int, reference: int) -> list[tuple[int, int]]:
    """(previous, frame) pairs walking outwards from the reference: forwards, then backwards."""
    return [(t - 1, t) for t in range(reference + 1, F)] + [(t + 1, t) for t in range(reference - 1, -1, -1)]


def align_sequence(
    csps_per_frame: Sequence,
    frames: Sequence[FrameImages],
    reference: int = 0,
    strategy: str = "chain+refine",
    progress: Callable[[int, int, str], None] | None = None,
    options: AlignOptions = DEFAULT_ALIGN,
    init: np.ndarray | None = None,
) -> tuple[np.ndarray, list[AlignInfo]]:
    """Poses (F, 4, 4), ``X_t = M_t X_ref``, and the ``AlignInfo`` of every alignment run.

    csps_per_frame: F CSP sets (``CSPSet`` or anything with positions/colors/visible); frames: F
    ``FrameImages``. strategy: one of ``STRATEGIES`` (see module docstring). progress:
    ``progress(done, total, message)`` after each pairwise alignment. options: how each pair is
    aligned (``AlignOptions``). init: (F, 4, 4) initial poses, or None (see the module docstring).
    A frame with too few usable CSPs raises ValueError naming it (``FrameImages.label`` or its index).
    """
    F = len(frames)
    if len(csps_per_frame) != F:
        raise ValueError(f"{len(csps_per_frame)} CSP sets for {F} frames")
    if not 0 <= reference < F:
        raise ValueError(f"reference frame {reference} outside 0..{F - 1}")
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, not {strategy!r}")
    frames = [f if f.label else f.with_label(str(i)) for i, f in enumerate(frames)]
    csps = [as_csps(c) for c in csps_per_frame]
    if init is not None and np.shape(init) != (F, 4, 4):
        raise ValueError(f"initial poses of shape {np.shape(init)} for {F} frames")
    poses = np.tile(np.eye(4), (F, 1, 1))
    infos: list[AlignInfo] = []
    order = pair_order(F, reference)
    if init is not None:
        poses = np.array(init, dtype=np.float64)
        poses[reference] = np.eye(4)
        strategy = "refine"
    else:
        options = replace(options, keep_share=0.0)  # only a given pose is kept: not a chain's guess
    total = len(order) * (2 if strategy == "chain+refine" else 1)
    done = 0

    def report(message: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, message)

    if strategy in ("chain", "chain+refine"):
        step: dict[int, np.ndarray] = {}  # motion prev -> t, per frame
        for prev, t in order:
            # Constant velocity: the step into `prev` predicts the step out of it.
            start = step.get(prev, np.eye(4))
            M, info = align_pair(csps[prev], frames[prev], csps[t], frames[t], init=start, options=options)
            step[t] = M
            poses[t] = M @ poses[prev]
            infos.append(info)
            report(f"chain {prev}->{t}")
    if strategy in ("to-reference", "chain+refine", "refine"):
        before = {t: prev for prev, t in order}  # each frame's neighbour nearer the reference
        for prev, t in order:
            if strategy in ("chain+refine", "refine"):
                start = poses[t]
            elif prev in before:
                # Constant velocity from the two poses already found nearer the reference.
                start = poses[prev] @ np.linalg.inv(poses[before[prev]]) @ poses[prev]
            else:
                start = poses[prev]
            ref = reference
            M, info = align_pair(csps[ref], frames[ref], csps[t], frames[t], init=start, options=options)
            poses[t] = M
            infos.append(info)
            report(f"refine {ref}->{t}")
    return poses, infos
