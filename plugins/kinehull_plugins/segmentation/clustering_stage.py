"""The ``initializer/motion-clustering`` stage: parts from clusters of the motions of contour pieces.

1. *Groups* of contour pieces of the reference frame (frame 0), seeds spread over the CSP cloud.
2. *Tracks*: every group's motion from frame 0 to each frame t, fitted directly (one-way: the
   group's frame-0 CSPs into frame t's images), all groups in one batched LM (``group_fit``), each
   from two starts: its pose in frame t-1 and that pose moved on at the velocity of t-2 -> t-1;
   a fit far from that prediction counts its cost more (``continuity_score``), and each group then
   tries its nearest groups' motions (``adopt_neighbours``). No chaining of pair motions, so one
   frame's error is not carried into the later ones.
3. *Clusters*: greedy consensus clusters (``consensus_clusters``) of how differently two groups'
   tracks move their points (``trajectory_distances``, metres over all frames), one per part.
4. *Part motions*: per frame, each cluster's motion refitted to the CSPs of all its groups, from the
   member's pose that explains them best.
5. *Labels*: every CSP of every frame goes to the part whose motion explains it best (Eq. 7 on its
   median error over partner frames, ``label_by_motions``); a few spread partners for the labels
   that only choose the next round's CSPs, every frame for the last. (Optional, off by default:
   ``grow`` rounds refitting each part one-way to the frame-0 CSPs it won; the two-way rounds
   refit each part to those CSPs anyway.)
6. *Two-way*: each part's motion into frame t refitted with both frames' CSPs that it won (Eq. 4,
   ``align_pair``), frame by frame, its CSPs of a frame where it won too few chosen afresh from its
   prediction, and every CSP labelled again (``two_way`` rounds).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from kinehull.artifacts import MultiViewSequence, RigidMotions, Segmentation, SurfacePoints
from kinehull.geometry.rigid import invert
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.aligner.align import AlignOptions, align_pair
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.error_model import ErrorOptions
from kinehull_plugins.aligner.frames import FrameImages

from .classify import NEITHER, classify
from .clustering import (
    Pieces,
    consensus_clusters,
    contour_pieces,
    nearest_groups,
    piece_groups,
    point_moments,
    spread_seeds,
    trajectory_distances,
)
from .group_fit import CSPGroups, adopt_neighbours, best_candidates, continuity_score, fit_best
from .inputs import describe_capture, sequence_inputs
from .point_error import motion_point_errors, sequence_point_errors


@dataclass(frozen=True)
class ClusterOptions:
    """parts: clusters (k). pieces_per_group: pieces per tracked group. samples: groups seeded.
    min_group_csps: smaller groups are not tracked. outlier_distance: radius (metres of track
    distance) of a cluster (``consensus_clusters``). distinct_ratio: see ``distinct``. part_points:
    CSPs (evenly spread) of a part's refit. starts: member tracks tried as a part's start in each
    frame. grow: refit-and-relabel rounds. two_way: rounds of two-way refits and relabelling
    (``two_way_parts``). thin_share: a part's frame with fewer CSPs than this share of its median
    count is relabelled from the part's prediction in ``two_way_parts``. early_partners: partner
    frames (spread) of the labellings before the last two-way round's. continuity: metres, how far from
    its constant-velocity prediction a fit may move its CSPs before its cost counts double
    (``fit_best``'s ``radius``). neighbours: nearest groups whose motions a group tries in each frame
    (``adopt_neighbours``). align: how each motion is fitted (``group_fit``): two
    pyramid levels, because a forearm's group tracked at full resolution alone lost its track in
    frame 1 of the 20-frame elbow exercise (9 cm off), with the half-resolution level first it stayed
    within 2 cm over 10 frames."""

    parts: int = 2
    pieces_per_group: int = 6
    samples: int = 48
    min_group_csps: int = 24
    outlier_distance: float = 0.05
    distinct_ratio: float = 4.0
    part_points: int = 1000
    starts: int = 8
    grow: int = 0
    two_way: int = 2
    early_partners: int = 6
    thin_share: float = 0.5
    continuity: float = 0.3
    neighbours: int = 3
    align: AlignOptions = AlignOptions(min_csps=0, levels=2, reweights=2, max_iters=20)


def reference_groups(csps: CSPSet, pieces: Pieces, options: ClusterOptions, rng: np.random.Generator) -> CSPGroups:
    """The groups of contour pieces of the reference frame that are fitted (``piece_groups`` of spread seeds)."""
    seeds = spread_seeds(pieces.centroid, options.samples, rng)
    groups = [
        g
        for g in piece_groups(pieces, seeds, options.pieces_per_group)
        if pieces.size[g].sum() >= options.min_group_csps
    ]
    if len(groups) < options.parts:
        raise ValueError(
            f"frame 0: {len(groups)} groups of {options.min_group_csps}+ CSPs from {len(pieces)} contour "
            f"pieces, fewer than the {options.parts} parts (shorter pieces, more pieces per group?)"
        )
    return CSPGroups.of(csps, [pieces.rows(g) for g in groups])


def predicted(poses: np.ndarray, t: int, radius: float) -> tuple[np.ndarray, float]:
    """(S, 4, 4) constant-velocity guess of frame t from poses (S, F, 4, 4) of frames t-1, t-2, and
    the ``radius`` to score fits against it by (``continuity_score``): infinite in frame 1, where
    there is no velocity yet and the guess (no motion) is no prediction."""
    prev = poses[:, t - 1]
    if t < 2:
        return prev, np.inf
    return prev @ np.linalg.inv(poses[:, t - 2]) @ prev, radius


def track_groups(
    groups: CSPGroups,
    frames: list[FrameImages],
    options: AlignOptions,
    radius: float,
    neighbours: int,
    progress: Callable[[int, int], None] | None = None,
) -> np.ndarray:
    """(S, F, 4, 4) each group's motion from frame 0 to every frame (see the module docstring, 2)."""
    F = len(frames)
    poses = np.tile(np.eye(4), (groups.n, F, 1, 1))
    _, centre, _ = point_moments(groups.csps.positions, groups.group, groups.n)
    around = nearest_groups(centre, neighbours)
    for t in range(1, F):
        guess, r = predicted(poses, t, radius)
        starts = np.stack([poses[:, t - 1], guess]) if t >= 2 else poses[None, :, 0]
        fit = fit_best(groups, frames[0], frames[t], starts, options, guess, r)
        poses[:, t] = adopt_neighbours(groups, frames[0], frames[t], fit, around, options, guess, r)
        if progress is not None:
            progress(t, F - 1)
    return poses


def cluster_tracks(
    groups: CSPGroups, tracks: np.ndarray, options: ClusterOptions
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Medoids (k,), assignment (S,) (-1: none) of the groups' tracks (S, F, 4, 4), the cluster with
    the most groups first, and the (S, S) track distances (metres)."""
    count, mean, second = point_moments(groups.csps.positions, groups.group, groups.n)
    D = trajectory_distances(tracks, count, mean, second, 2 * options.outlier_distance)
    medoids, assign = consensus_clusters(D, options.parts, options.outlier_distance)
    return medoids, assign, D


def fit_parts(
    part_csps: CSPGroups, frames: list[FrameImages], starts: np.ndarray, options: AlignOptions, radius: float
) -> np.ndarray:
    """(P, F, 4, 4) each part's motion from frame 0: its frame-0 CSPs ``part_csps`` (P groups)
    tracked frame by frame, like a group (``track_groups``), from two starts: the best of the given
    starts (K, P, F, 4, 4) there (least ``continuity_score``), and the part's own pose in frame t-1
    moved on at its velocity. Why its own too: the members' tracks can all be lost in some frames
    (the elbow's forearm cluster, one or two groups, lost from frame 11 on), while the part, with all
    its members' CSPs, keeps its track."""
    poses = np.tile(np.eye(4), (part_csps.n, len(frames), 1, 1))
    for t in range(1, len(frames)):
        guess, r = predicted(poses, t, radius)
        choice = best_candidates(part_csps, frames[0], frames[t], starts[:, :, t], options, guess, r)
        given = starts[choice.best, np.arange(part_csps.n), t]
        tries = np.stack([given, guess]) if t >= 2 else given[None]
        poses[:, t] = fit_best(part_csps, frames[0], frames[t], tries, options, guess, r).motions
    return poses


def frame0_labels(
    csps: CSPSet,
    frame: FrameImages,
    frame0: FrameImages,
    motions: np.ndarray,
    options: ErrorOptions,
    rule: str,
    tau: float,
) -> np.ndarray:
    """(N,) Eq. 7 labels of one frame's CSPs, each part's error taken in frame 0 alone: the CSPs carried
    back there by the inverse of each part's motion (P, 4, 4) from frame 0, raised by ``noise_floor``
    as in ``label_by_motions``."""
    errors = np.stack([motion_point_errors(csps, frame, frame0, invert(M), options) for M in motions])
    return classify(errors + noise_floor([errors]), tau, rule)


#: Metres (RMS over a part's CSPs): two starts of a fit this close are one (the LM ends at one minimum from both).
SAME_START = 0.002


def two_way_parts(
    csps: list[CSPSet],
    frames: list[FrameImages],
    poses: np.ndarray,
    labels: list[np.ndarray],
    options: ClusterOptions,
    rule: str = "ratio",
    tau: float = 0.5,
) -> np.ndarray:
    """(P, F, 4, 4) each part's motion from frame 0 refitted two-way (Eq. 4, ``align_pair``): frame 0's
    CSPs labelled the part into frame t's images and frame t's CSPs labelled the part back into frame
    0's (``part_points`` of each, evenly spread), frame by frame, from two starts: its motion in
    ``poses`` (P, F, 4, 4) and the refitted motion of frame t-1 moved on at its velocity, the fit of
    least ``continuity_score`` (robust two-way cost) kept. ``labels``: per frame (N_t,), as
    ``label_by_motions`` with ``rule`` and ``tau``.

    Why: the one-way fit is wrong where the silhouettes of frame t do not hold the part's frame-0
    CSPs (the right shoulder exercise, frames 9-11: the arm end over end 60 cm off, at 0.6-0.8x
    the true motion's one-way cost, 2-4x its two-way cost). Frame t's own CSPs carried back to
    frame 0, where the arm hangs free of the body, are held there. The labels of frame t come from
    the one-way motions, so the rounds are repeated (``two_way``): each finds more of the part in
    the frames where the last one lost it.

    In a frame where the part won fewer than ``thin_share`` of its median count over the frames, its
    motion there was lost and its labels are no evidence of its CSPs: frame t's CSPs of the part are
    chosen afresh by ``frame0_labels``, the part's motion the prediction from the refitted t-1, t-2.
    So one round carries a track lost over several frames through all of them (the left shoulder,
    seed 1: lost from frame 13 on; each plain round found 1-3 more frames, leaving 6 CSPs of the
    arm in frame 17 after two).
    """
    P, F = poses.shape[:2]
    counts = np.array([[np.count_nonzero(lab == p) for lab in labels] for p in range(P)])
    thin = counts < options.thin_share * np.median(counts, axis=1, keepdims=True)
    out = np.tile(np.eye(4), (P, F, 1, 1))
    for p in range(P):  # a few parts
        source = csps[0].subset(np.flatnonzero(labels[0] == p)).spread_subset(options.part_points)
        one = CSPGroups.of(source, [np.arange(len(source))])
        for t in range(1, F):  # frame by frame: frame t's prediction is from the refitted t-1, t-2
            guess, r = predicted(out[p][None], t, options.continuity)
            won = labels[t]
            if thin[p, t]:
                motions = poses[:, t].copy()
                motions[p] = guess[0]
                won = frame0_labels(csps[t], frames[t], frames[0], motions, options.align.error_options, rule, tau)
            target = csps[t].subset(np.flatnonzero(won == p)).spread_subset(options.part_points)
            starts = [poses[p, t]]
            if one.shift(guess, poses[p, t][None])[0] > SAME_START:
                starts.append(guess[0])
            best = np.inf
            for start in starts:
                M, info = align_pair(source, frames[0], target, frames[t], start, options.align)
                score = continuity_score(one, np.array([info.cost]), M[None], guess, r)[0]
                if score < best:
                    best, out[p, t] = score, M
    return out


def reference_errors(csps: CSPSet, frames: list[FrameImages], poses: np.ndarray, options: ErrorOptions) -> np.ndarray:
    """(P, N) median error (Eq. 5-6) of frame 0's CSPs under each part's motion (P, F, 4, 4) into
    every other frame: ``sequence_point_errors`` of frame 0 alone."""
    return np.stack(
        [
            np.median(
                [motion_point_errors(csps, frames[0], frames[t], pose[t], options) for t in range(1, len(frames))],
                axis=0,
            )
            for pose in poses
        ]
    )


def distinct(part_csps: CSPGroups, frames: list[FrameImages], poses: np.ndarray, options: ClusterOptions) -> bool:
    """Whether every part moves differently from the others: its motion moves its CSPs more than
    ``outlier_distance`` from where every other part's motion puts them (``trajectory_distances``,
    averaged over the frames), and its CSPs' median error under every other part's motion is more
    than ``distinct_ratio`` times that under its own. So clusters that split one rigid body (nothing
    moving) are not parts: their motions agree, whatever CSPs each part won.

    ``part_csps`` are the frame-0 CSPs each part won in the last labelling (its cluster's when no grow
    or two-way round ran): the cluster of a limb can be one group of 24-60 CSPs, partly on the body
    beside it (the right elbow exercise: 317 under the forearm's motion against 187 under the
    body's, where the forearm's 80 CSPs are explained far better by their own)."""
    P = part_csps.n
    count, mean, second = point_moments(part_csps.csps.positions, part_csps.group, P)
    apart = trajectory_distances(poses, count, mean, second, np.inf)
    np.fill_diagonal(apart, np.inf)
    E = np.empty((P, P))
    for k in range(P):  # a few parts
        rows = np.flatnonzero(part_csps.group == k)
        E[k] = np.nanmedian(
            reference_errors(part_csps.csps.subset(rows), frames, poses, options.align.error_options), axis=1
        )
    own = np.diag(E).copy()
    np.fill_diagonal(E, np.inf)
    return bool(
        (apart.min(axis=1) > options.outlier_distance).all() and (E.min(axis=1) > options.distinct_ratio * own).all()
    )


def noise_floor(errors: list[np.ndarray]) -> float:
    """The typical error of a well-explained CSP: the median over CSPs of their least error (P, N_t) per frame."""
    least = np.concatenate([e.min(axis=0) for e in errors])
    least = least[np.isfinite(least)]
    return float(np.median(least)) if len(least) else 0.0


def label_by_motions(
    csps: list[CSPSet],
    frames: list[FrameImages],
    poses: np.ndarray,
    rule: str,
    tau: float,
    partners: np.ndarray | None = None,
) -> list[np.ndarray]:
    """Per frame (N_t,) int16 labels: Eq. 7 on each part's median error over every other frame (of
    ``partners`` where given: ``sequence_point_errors``), every error raised by ``noise_floor``.

    Why the floor: two motions that both explain a CSP leave it two errors at the noise level, whose
    ratio is noise too. Raised by the noise level, their ratio is near 1 and the CSP goes to
    neither, as Eq. 7 means for a CSP that no part explains clearly (the margin rule is unchanged).
    So a cluster whose motion is the same as another's (nothing moves) wins no CSPs.
    """
    per_part = [sequence_point_errors(csps, frames, poses[p], partners=partners) for p in range(len(poses))]
    errors = [np.stack([e[t] for e in per_part]) for t in range(len(frames))]
    floor = noise_floor(errors)
    return [classify(e + floor, tau, rule) for e in errors]


def largest_first(labels: list[np.ndarray], P: int) -> np.ndarray:
    """(P,) part order, most CSPs first (ties: lower index first)."""
    every = np.concatenate(labels)
    return np.argsort(-np.bincount(every[every >= 0], minlength=P), kind="stable")


def part_groups(csps: CSPSet, rows: list[np.ndarray], n: int) -> CSPGroups:
    """One group per part of at most ``n`` of its CSPs (evenly spread through ``rows``)."""
    keep = [r[np.linspace(0, len(r) - 1, n).round().astype(np.intp)] if len(r) > n else r for r in rows]
    return CSPGroups.of(csps, keep)


@dataclass(frozen=True)
class ClusteringResult:
    """labels: per frame (N_t,) int16, part 0 the largest, NEITHER -1. poses (P, F, 4, 4) of each
    part from frame 0 in that order. tracks (S, F, 4, 4) and assign (S,) of the groups (cluster
    in part order, before the grow rounds). distinct: see ``distinct``."""

    labels: list[np.ndarray]
    poses: np.ndarray
    tracks: np.ndarray
    assign: np.ndarray
    distinct: bool


def motion_clustering(
    csps: list[CSPSet],
    frames: list[FrameImages],
    pieces: Pieces,
    options: ClusterOptions,
    rng: np.random.Generator,
    rule: str = "ratio",
    tau: float = 0.5,
    progress: Callable[[str, int, int], None] | None = None,
) -> ClusteringResult:
    """The parts of a sequence from the motions of groups of frame 0's contour ``pieces`` (see the module docstring)."""
    P = options.parts
    groups = reference_groups(csps[0], pieces, options, rng)
    tracks = track_groups(
        groups,
        frames,
        options.align,
        options.continuity,
        options.neighbours,
        None if progress is None else lambda d, n: progress("tracks", d, n),
    )
    medoids, assign, D = cluster_tracks(groups, tracks, options)
    members = [np.flatnonzero(assign == k) for k in range(P)]
    unions = part_groups(groups.csps, [np.flatnonzero(np.isin(groups.group, m)) for m in members], options.part_points)
    # Starts per frame: the tracks there of the members nearest the medoid, the one that explains
    # the whole cluster best (a member that lost its track in that frame explains only itself).
    near = [m[np.argsort(D[medoids[k], m], kind="stable")][: options.starts] for k, m in enumerate(members)]
    starts = np.stack([tracks[np.resize(m, options.starts)] for m in near], axis=1)  # (K, P, F, 4, 4)
    poses = fit_parts(unions, frames, starts, options.align, options.continuity)
    grown = unions
    for _ in range(options.grow):
        errors = reference_errors(csps[0], frames, poses, options.align.error_options)
        won = classify(errors + noise_floor([errors]), tau, rule)
        rows = [np.flatnonzero(won == k) for k in range(P)]
        if min(len(r) for r in rows) < options.min_group_csps:
            break
        grown = part_groups(csps[0], rows, options.part_points)
        poses = fit_parts(grown, frames, poses[None], options.align, options.continuity)
    # Labels that only choose the next two-way round's CSPs are medians over a few partner frames.
    early = np.unique(np.linspace(0, len(frames) - 1, options.early_partners).round().astype(np.intp))
    labels = label_by_motions(csps, frames, poses, rule, tau, early if options.two_way else None)
    for k in range(options.two_way):
        if min((labels[0] == q).sum() for q in range(P)) < options.min_group_csps:
            break
        poses = two_way_parts(csps, frames, poses, labels, options, rule, tau)
        labels = label_by_motions(csps, frames, poses, rule, tau, early if k + 1 < options.two_way else None)
        grown = part_groups(csps[0], [np.flatnonzero(labels[0] == k) for k in range(P)], options.part_points)
    is_distinct = distinct(grown, frames, poses, options)
    order = largest_first(labels, P)
    rank = np.empty(P, np.int16)
    rank[order] = np.arange(P)
    labels = [np.where(lab >= 0, rank[np.maximum(lab, 0)], NEITHER).astype(np.int16) for lab in labels]
    assign = np.where(assign >= 0, rank[np.maximum(assign, 0)], -1)
    return ClusteringResult(labels, poses[order], tracks, assign, is_distinct)


class MotionClusteringParams(Params):
    parts: int = Field(2, ge=2, le=9, description="clusters, one per part")
    part_names: tuple[str, ...] | None = Field(
        None, description="names of the parts, largest first (None: 'dominant', 'other' for 2, else part0, ...)"
    )
    piece_length: int = Field(8, ge=1, description="contour samples per piece (x the CSP stage's step in pixels)")
    pieces_per_group: int = Field(
        6, ge=1, description="pieces per tracked group: a seed and its nearest of other cameras"
    )
    samples: int = Field(48, ge=2, description="groups seeded in frame 0 and tracked")
    min_group_csps: int = Field(24, ge=6, description="groups with fewer CSPs are not tracked")
    outlier_distance: float = Field(
        0.05, gt=0, description="metres: tracks that move the points this much apart are not one cluster"
    )
    distinct_ratio: float = Field(
        4.0,
        gt=1,
        description="a cluster is a part of its own where the others' motions explain its CSPs this much worse",
    )
    grow: int = Field(0, ge=0, description="rounds of refitting each part one-way to the frame-0 CSPs it won")
    two_way: int = Field(
        2, ge=0, description="rounds of refitting each part two-way to the CSPs it won in both frames, then relabelling"
    )
    continuity: float = Field(
        0.3, gt=0, description="metres: a fit this far from its predicted motion counts its cost twice"
    )
    neighbours: int = Field(3, ge=0, description="nearest groups whose motions each group tries in every frame")
    levels: int = Field(2, ge=1, le=4, description="image pyramid levels of each motion fit")
    rule: Literal["margin", "ratio"] = Field("ratio", description="Eq. 7 rule labelling the CSPs")
    tau: float = Field(0.5, gt=0, description="Eq. 7 margin (error units) or ratio (0..1)")
    min_part_share: float = Field(
        0.02, ge=0, le=1, description="a part with fewer labelled CSPs than this share is an error (nothing moves)"
    )
    # A random sampling can miss a limb that moves (one draw of 3 on the noise-free right shoulder
    # with the body model's CSPs): a further draw, as RANSAC restarts, before "nothing moves".
    draws: int = Field(
        2, ge=1, description="samplings tried (each seeded afresh) before clusters that do not move apart are an error"
    )

    @model_validator(mode="after")
    def _names(self) -> MotionClusteringParams:
        if self.part_names is not None and len(self.part_names) != self.parts:
            raise ValueError(f"part_names has {len(self.part_names)} names for {self.parts} parts")
        return self

    def names(self) -> tuple[str, ...]:
        if self.part_names is not None:
            return self.part_names
        return ("dominant", "other") if self.parts == 2 else tuple(f"part{p}" for p in range(self.parts))


NOTHING_MOVES = "nothing seems to move differently from the rest; is a part really moving against it?"


class MotionClustering(Stage):
    """Parts from clusters of the tracks of groups of contour pieces (paper §3.2), largest part first."""

    kind = "initializer"
    name = "motion-clustering"
    Params = MotionClusteringParams
    inputs = {"points": Port(SurfacePoints), "sequence": Port(MultiViewSequence)}
    outputs = {
        "segmentation": Port(Segmentation, "part 0 the largest, neither -1"),
        "motions": Port(RigidMotions, "each part's motion from frame 0, in part order"),
    }

    def run(self, ctx: Context, points: SurfacePoints, sequence: MultiViewSequence) -> dict:
        p: MotionClusteringParams = self.params  # type: ignore[assignment]
        csps, frames = sequence_inputs(points, sequence, "motion clustering")
        frames = [f.with_label(name) for f, name in zip(frames, sequence.frame_names)]
        f0 = points.frames[0]
        pieces = contour_pieces(f0["camera"], f0["contour"], f0["contour_index"], f0["positions"], p.piece_length)
        options = ClusterOptions(
            parts=p.parts,
            pieces_per_group=p.pieces_per_group,
            samples=p.samples,
            min_group_csps=p.min_group_csps,
            outlier_distance=p.outlier_distance,
            distinct_ratio=p.distinct_ratio,
            grow=p.grow,
            two_way=p.two_way,
            continuity=p.continuity,
            neighbours=p.neighbours,
            align=replace(ClusterOptions.align, levels=p.levels),
        )
        where = describe_capture(sequence)
        for draw in range(p.draws):
            try:
                result = motion_clustering(csps, frames, pieces, options, ctx.rng(draw), p.rule, p.tau, ctx.progress)
            except ValueError as exc:
                raise StageError(f"{where}: {exc}") from None
            if result.distinct:
                break
            if draw + 1 < p.draws:
                ctx.warn(f"sampling {draw + 1} of {p.draws}: the motion clusters do not move apart; sampling again")
        else:
            raise StageError(
                f"{where}: in {p.draws} sampling(s) the {p.parts} motion clusters do not move differently from each "
                f"other (each explaining its own CSPs {p.distinct_ratio:g}x better than the others' motions): "
                f"{NOTHING_MOVES}"
            )
        counts = np.bincount(np.concatenate(result.labels) + 1, minlength=p.parts + 1)[1:]
        total = sum(len(lab) for lab in result.labels)
        if counts.min() < p.min_part_share * total:
            raise StageError(
                f"{where}: the smallest of {p.parts} motion clusters explains best only {counts.min()} of {total} "
                f"CSPs (less than min_part_share {p.min_part_share:.0%}): {NOTHING_MOVES}"
            )
        names = p.names()
        seg = Segmentation.for_points(points, result.labels, names)
        poses = result.poses
        motions = RigidMotions(poses, names, tuple(sequence.frame_names), 0, np.full(poses.shape[:2], np.nan))
        return {"segmentation": seg, "motions": motions}
