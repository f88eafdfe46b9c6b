"""The body model as the tracker takes it: a kinematic tree and each part's coloured points.

Its fields are the BodyModel artifact's (contract 3: tree, per-part points in part frames, colours,
reference pose), so a BodyModel converts with ``TrackModel.of``; the studio's true surface gives
one too (``studio_model``), which separates tracker error from model error in tests and benchmarks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from kinehull.geometry.kinematics import KinematicTree

from .visibility import part_capsules

NORMAL_NEIGHBOURS = 12  # points per local plane fit: enough to average out sampling, small against a limb


@dataclass(frozen=True, eq=False)
class TrackModel:
    """tree: the skeleton (P parts). points: P arrays (N_p, 3) float64 in the parts' frames (origin
    the proximal joint centre, axes the world axes of the reference pose, i.e. the tree's zero
    rotations). colors: P arrays (N_p, 3) 0..255. reference_pose: (n_dof,).

    Derived, flat over all N points: part (N,) part index, local (N, 3), rgb (N, 3) float64,
    normals (N, 3) unit outward normals in the part frames (``estimate_normals``).
    """

    tree: KinematicTree
    points: tuple[np.ndarray, ...]
    colors: tuple[np.ndarray, ...]
    reference_pose: np.ndarray
    part: np.ndarray = field(init=False, repr=False)
    local: np.ndarray = field(init=False, repr=False)
    rgb: np.ndarray = field(init=False, repr=False)
    normals: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        P = len(self.tree.part_names)
        if len(self.points) != P or len(self.colors) != P:
            raise ValueError(f"the model has {P} parts but {len(self.points)} point and {len(self.colors)} colour sets")
        pts = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in self.points]
        cols = [np.asarray(c, dtype=np.float64).reshape(-1, 3) for c in self.colors]
        for name, p, c in zip(self.tree.part_names, pts, cols):
            if len(p) != len(c):
                raise ValueError(f"part {name!r}: {len(p)} points but {len(c)} colours")
            if len(p) < 3:
                raise ValueError(f"part {name!r}: {len(p)} points; tracking a part needs at least 3")
        ref = np.asarray(self.reference_pose, dtype=np.float64)
        if ref.shape != (self.tree.n_dof,):
            raise ValueError(f"reference pose has shape {ref.shape}, expected ({self.tree.n_dof},)")
        object.__setattr__(self, "points", tuple(pts))
        object.__setattr__(self, "colors", tuple(cols))
        object.__setattr__(self, "reference_pose", ref)
        object.__setattr__(self, "part", np.repeat(np.arange(P), [len(p) for p in pts]))
        object.__setattr__(self, "local", np.concatenate(pts))
        object.__setattr__(self, "rgb", np.concatenate(cols))
        object.__setattr__(self, "normals", np.concatenate([estimate_normals(p) for p in pts]))

    @classmethod
    def of(cls, model: Any) -> TrackModel:
        """From anything with BodyModel's fields (``tree``, ``points``, ``colors``, ``reference_pose``)."""
        return cls(model.tree, tuple(model.points), tuple(model.colors), np.asarray(model.reference_pose))

    def __len__(self) -> int:
        return len(self.local)

    @cached_property
    def capsules(self) -> tuple[np.ndarray, np.ndarray]:
        """Each part's capsule in its frame (``visibility.part_capsules``): ends (P, 2, 3), radii (P,)."""
        return part_capsules(self.points)

    @cached_property
    def tree_arrays(self) -> tuple[np.ndarray, ...]:
        """The tree as ``kernels.motions_and_screws`` takes it: parents, children (J,), offsets
        (J, 3), rotvec_index, rotvec_scale (1 + J, 3), is_hinge (J,), hinge_axes (J, 3) (0 for a
        ball joint), first (J,) each joint's first DOF."""
        tree = self.tree
        lay = tree._dof_layout  # the tree's own index arrays, so that the two cannot disagree
        first = [s.start for s in list(tree.dof_slices().values())[2:]]
        return (
            np.array(tree.parents, np.intp), np.array(tree.children, np.intp), np.ascontiguousarray(tree.offsets),
            lay.rotvec_index.astype(np.intp), np.ascontiguousarray(lay.rotvec_scale), np.array(tree.is_hinge),
            np.nan_to_num(tree.hinge_axes), np.array(first, np.intp),
        )  # fmt: skip

    @cached_property
    def segment_axes(self) -> np.ndarray:
        """(J, 3) unit direction of each joint's child segment in the child's frame: towards the
        child's own child joint, or for a leaf towards its points' centroid."""
        tree = self.tree
        out = np.empty((len(tree.joint_names), 3))
        for j, child in enumerate(tree.children):
            below = [k for k, p in enumerate(tree.parents) if p == child]
            a = tree.offsets[below[0]] if below else self.points[child].mean(axis=0)
            out[j] = a / max(float(np.linalg.norm(a)), 1e-12)
        return out

    def world_capsules(self, T: np.ndarray) -> np.ndarray:
        """(P, 2, 3) capsule ends in the world, for part motions T (P, 4, 4)."""
        ends = self.capsules[0]
        return np.einsum("pij,pkj->pki", T[:, :3, :3], ends) + T[:, None, :3, 3]

    def tips(self) -> np.ndarray:
        """(P, 3) each leaf part's tip in its frame, the point farthest from its origin (a hand's,
        a foot's end); NaN rows for the root and the parts with children."""
        out = np.full((len(self.points), 3), np.nan)
        for p, x in enumerate(self.points):
            if p != 0 and p not in self.tree.parents:
                out[p] = x[np.argmax(np.linalg.norm(x, axis=1))]
        return out

    def world(self, pose: np.ndarray) -> np.ndarray:
        """(N, 3) world positions of every point at ``pose`` (n_dof,)."""
        T = self.tree.forward(pose)
        return np.einsum("nij,nj->ni", T[self.part, :3, :3], self.local) + T[self.part, :3, 3]

    def world_normals(self, pose: np.ndarray) -> np.ndarray:
        """(N, 3) world normals at ``pose``."""
        T = self.tree.forward(pose)
        return np.einsum("nij,nj->ni", T[self.part, :3, :3], self.normals)


def evenly_spread(count: int, n: int) -> np.ndarray:
    """Indices of ``min(n, count)`` items evenly spread over ``count`` (the first and last included)."""
    return np.linspace(0, count - 1, min(n, count)).round().astype(np.intp)


def estimate_normals(points: np.ndarray, k: int = NORMAL_NEIGHBOURS) -> np.ndarray:
    """(N, 3) unit normals of a part's surface points (N, 3): the least-variance direction of each
    point's k nearest neighbours, turned away from the part's centroid.

    Why away from the centroid: a part is near-convex (capsules, ellipsoids, a torso), so a surface
    point's outward normal has a positive component along ``X - centroid``; the model carries no
    normals of its own (CSPs come from bounding edges).
    """
    k = min(k, len(points))
    _, nb = cKDTree(points).query(points, k)
    local = points[nb] - points[nb].mean(axis=1, keepdims=True)  # (N, k, 3)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))
    n = vecs[:, :, 0]  # eigenvector of the smallest eigenvalue
    flip = np.einsum("ni,ni->n", n, points - points.mean(axis=0)) < 0
    n[flip] *= -1
    return n


def studio_model(subject: Any, points_per_part: int = 400, seed: int = 0, light: Any = None) -> TrackModel:
    """The studio subject's true surface as a model: ``points_per_part`` uniform samples per part
    (``Subject.sample_surface``) at its rest pose, coloured 0..255 as a camera saw them there: the
    albedo, shaded by ``light`` (a ``studio.texture.Light``, or None for pure albedo) with the rest
    pose's normals (the rest pose's part axes are the world axes)."""
    pts, cols = [], []
    for p in range(len(subject.part_names)):
        x, n = subject.sample_surface(p, points_per_part, seed)
        shade = 1.0 if light is None else light.intensity(n)[:, None]
        pts.append(x)
        cols.append(np.clip(255.0 * subject.albedo(p, x) * shade, 0.0, 255.0))
    return TrackModel(subject.tree, tuple(pts), tuple(cols), subject.rest_pose())
