"""Motion-clustering initialisation (paper §3.2): cut the silhouette contours into pieces, track
groups of pieces over the sequence, cluster the tracks, one cluster per part.

A piece is a run of consecutive boundary samples of one camera's contour, so its CSPs lie next to
each other on the surface and, unless the piece straddles a joint, on one rigid part. A group is a
seed piece and its nearest pieces seen by other cameras: several views of one patch of surface, so
the motion fitted to it is better constrained than one piece's. Pure numpy on plain arrays; the
fits are ``group_fit.py``'s, the stage ``clustering_stage.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pieces:
    """Contour pieces of one frame's CSPs.

    piece: (N,) int64 piece of every CSP, 0..K-1. camera: (K,) source camera of each piece.
    centroid: (K, 3) mean CSP position (metres). size: (K,) CSPs in each piece.
    """

    piece: np.ndarray
    camera: np.ndarray
    centroid: np.ndarray
    size: np.ndarray

    def __len__(self) -> int:
        return len(self.size)

    def rows(self, pieces: np.ndarray) -> np.ndarray:
        """(M,) sorted CSP rows of the given pieces."""
        return np.flatnonzero(np.isin(self.piece, pieces))


def contour_pieces(
    camera: np.ndarray, contour: np.ndarray, index: np.ndarray, positions: np.ndarray, length: int
) -> Pieces:
    """Cut every (camera, contour) into pieces of ``length`` consecutive boundary samples.

    camera, contour, index: (N,) the CSPs' places on their source camera's contours (``index`` in
    contour order, with the gaps of samples that gave no CSP); positions (N, 3). A piece is the CSPs
    whose ``index // length`` agree on one contour, so a piece spans ``length`` samples of the
    contour, fewer CSPs where samples were dropped.
    """
    if length < 1:
        raise ValueError(f"piece length must be at least 1 sample, got {length}")
    key = np.stack([camera, contour, index // length], axis=1).astype(np.int64)
    if not len(key):
        return Pieces(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64))
    uniq, piece = np.unique(key, axis=0, return_inverse=True)
    piece = piece.ravel()
    size = np.bincount(piece, minlength=len(uniq))
    centroid = np.stack([np.bincount(piece, positions[:, k], len(uniq)) for k in range(3)], axis=1) / size[:, None]
    return Pieces(piece, uniq[:, 0], centroid, size)


def spread_seeds(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(min(n, K),) indices of points (K, 3) spread over the cloud: farthest-point sampling from a
    random first point. Spread rather than uniform, so that a small limb gets seeds in proportion
    to its extent, not to its share of the contour (a forearm holds a few % of the CSPs)."""
    K = len(points)
    n = min(n, K)
    if n <= 0:
        return np.zeros(0, np.intp)
    seeds = np.empty(n, np.intp)
    seeds[0] = rng.integers(K)
    d = np.linalg.norm(points - points[seeds[0]], axis=1)
    for i in range(1, n):  # n seeds (tens), each step vectorised over the K pieces
        seeds[i] = int(np.argmax(d))
        d = np.minimum(d, np.linalg.norm(points - points[seeds[i]], axis=1))
    return seeds


def piece_groups(pieces: Pieces, seeds: np.ndarray, per_group: int) -> list[np.ndarray]:
    """Per seed piece, the seed and its ``per_group - 1`` nearest pieces (centroid distance) of
    other cameras, as (<= per_group,) piece indices."""
    groups = []
    for s in seeds:  # tens of groups, each vectorised over the pieces
        d = np.linalg.norm(pieces.centroid - pieces.centroid[s], axis=1)
        d[pieces.camera == pieces.camera[s]] = np.inf
        others = np.argsort(d)[: max(per_group - 1, 0)]
        groups.append(np.r_[s, others[np.isfinite(d[others])]])
    return groups


def nearest_groups(centres: np.ndarray, k: int) -> np.ndarray:
    """(S, min(k, S-1)) for each of S points (S, 3) the indices of its k nearest others, nearest first."""
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return np.argsort(d, axis=1, kind="stable")[:, : min(k, len(centres) - 1)]


def point_moments(positions: np.ndarray, group: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per group of points: count (n,), mean (n, 3) and second moment ``E[x x^T]`` (n, 3, 3).

    positions (M, 3); group (M,) 0..n-1."""
    count = np.bincount(group, minlength=n).astype(np.float64)
    safe = np.maximum(count, 1.0)[:, None]
    mean = np.stack([np.bincount(group, positions[:, k], n) for k in range(3)], axis=1) / safe
    outer = (positions[:, :, None] * positions[:, None, :]).reshape(-1, 9)
    second = np.stack([np.bincount(group, outer[:, k], n) for k in range(9)], axis=1) / safe
    return count, mean, second.reshape(n, 3, 3)


def trajectory_distances(
    poses: np.ndarray, count: np.ndarray, mean: np.ndarray, second: np.ndarray, clip: float
) -> np.ndarray:
    """(S, S) how differently two groups' motions move their points: per frame, the RMS over the
    points of both groups of ``|M_a x - M_b x|`` (metres), clipped at ``clip``, averaged over frames.

    poses (S, F, 4, 4) each group's motion from the reference frame; count, mean, second: the
    groups' ``point_moments``. Closed form per pair and frame: with ``A = R_a - R_b``, ``d = t_a -
    t_b`` and the pooled moments ``m``, ``Q`` of the two groups, the mean of ``|A x + d|^2`` is
    ``tr(A Q A^T) + 2 d^T A m + |d|^2``. The motion's effect on the groups' own points rather than a
    distance between 6D motion vectors: two motions that move these points alike are one part's
    whatever their parameters (a turn about a joint and a shift agree near the joint, not far out),
    and the result is in metres. Clipped per frame, so a few frames where a group lost its track do
    not outweigh the others.
    """
    w = count[:, None] / np.maximum(count[:, None] + count[None, :], 1.0)  # (S, S) share of group a
    m = w[..., None] * mean[:, None] + (1 - w[..., None]) * mean[None, :]  # (S, S, 3)
    Q = w[..., None, None] * second[:, None] + (1 - w[..., None, None]) * second[None, :]  # (S, S, 3, 3)
    R, t = poses[:, :, :3, :3], poses[:, :, :3, 3]
    A = R[:, None] - R[None, :]  # (S, S, F, 3, 3)
    d = t[:, None] - t[None, :]  # (S, S, F, 3)
    quad = np.einsum("abfij,abjk,abfik->abf", A, Q, A)
    cross = 2 * np.einsum("abfi,abfij,abj->abf", d, A, m)
    ms = np.maximum(quad + cross + (d**2).sum(-1), 0.0)
    return np.minimum(np.sqrt(ms), clip).mean(axis=2)


def consensus_clusters(distances: np.ndarray, k: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Medoids (k,) and assignment (S,) cluster 0..k-1, -1 for none, from distances (S, S).

    Greedy consensus: the first medoid is the sample with the most others within ``radius``, and
    its cluster those samples; the next medoid is chosen the same way among the samples left, and
    so on. Samples within ``radius`` of no medoid stay unassigned (-1). Why not k-medoids: a limb
    holds a few of the groups (the forearm 2-3 of 48), and k-medoids lowers its cost more by
    splitting the body's spread of many groups in two than by giving the limb's few their own
    cluster (measured on the elbow exercise: 34 and 30 groups, both body). A consensus count does
    not care how many samples the other clusters hold. Deterministic; ties go to the lower index.
    Raises ValueError when fewer than k clusters are found.
    """
    S = len(distances)
    near = np.asarray(distances) <= radius
    assign = np.full(S, -1, np.intp)
    medoids = []
    for c in range(k):  # k clusters (a few)
        left = assign < 0
        support = (near & left[None, :]).sum(axis=1)
        support[~left] = -1
        m = int(np.argmax(support))
        if support[m] <= 0:
            raise ValueError(f"{c} clusters of {S} motions, fewer than {k}")
        members = left & near[m]
        assign[members] = c
        medoids.append(m)
    return np.array(medoids, np.intp), assign
