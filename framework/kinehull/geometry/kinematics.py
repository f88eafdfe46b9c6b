"""Forward kinematics of a tree of rigid parts joined by ball joints (3 DOF) and hinges (1 DOF).

One definition shared by the studio's subject (which renders from it), the body-model builder
(which estimates its offsets and hinge axes) and the tracker (which fits its pose vector), so a
ground-truth pose and an estimated one mean the same thing.

Conventions:

- Part 0 is the root. Its pose is a rotation vector and a world translation (DOF 0:3 and 3:6).
- Each part's origin is its proximal joint centre; in the tree's zero pose every part's axes are
  the world axes. A joint ``j`` joins ``parents[j]`` to ``children[j]`` and sits at ``offsets[j]``
  in the parent's frame; a child moves as ``T_child = T_parent [R_j | offsets[j]]``.
- A ball joint's 3 DOF are a rotation vector in the parent's frame; a hinge's 1 DOF is an angle
  (radians) about its unit axis ``hinge_axes[j]`` in the parent's frame (NaN rows: ball joints).
- Pose vector: root rotation (3), root translation (3), then each joint's DOF in joint order.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.geometry.rigid import cross_rows, right_jacobian


@dataclass(frozen=True)
class _DofLayout:
    """Index arrays of the pose derivative (``KinematicTree.dof_screws``): ball_dofs (1 + B, 3) the
    root's rotation DOF, then each ball joint's; ball_parts (1 + B,) the part each rotates (the
    root, the joints' children); hinge_dofs, hinge_parents (H,), hinge_axes (H, 3); dof_child
    (n_dof - 6,) the child part of each joint DOF's joint; rotvec_index (1 + J, 3) and rotvec_scale
    (1 + J, 3): the root's and each joint's rotation vector is ``pose[rotvec_index] * rotvec_scale``."""

    ball_dofs: np.ndarray
    ball_parts: np.ndarray
    hinge_dofs: np.ndarray
    hinge_parents: np.ndarray
    hinge_axes: np.ndarray
    dof_child: np.ndarray
    rotvec_index: np.ndarray
    rotvec_scale: np.ndarray


@dataclass(frozen=True, eq=False)
class KinematicTree:
    """part_names (P,), joint_names (J,) with parents listed before their children, parents and
    children (J,) part indices, offsets (J, 3) metres in the parent's frame, hinge_axes (J, 3)
    unit axes in the parent's frame or NaN for a ball joint."""

    part_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    children: tuple[int, ...]
    offsets: np.ndarray
    hinge_axes: np.ndarray

    def __post_init__(self) -> None:
        P, J = len(self.part_names), len(self.joint_names)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        axes = np.asarray(self.hinge_axes, dtype=np.float64)
        if offsets.shape != (J, 3) or axes.shape != (J, 3):
            raise ValueError(f"offsets {offsets.shape} and hinge_axes {axes.shape} must both be ({J}, 3)")
        if len(self.parents) != J or len(self.children) != J:
            raise ValueError(f"parents and children need one entry per joint ({J})")
        if sorted(self.children) != list(range(1, P)):
            raise ValueError("every part but the root (part 0) must be the child of exactly one joint")
        placed = {0}
        for name, parent, child in zip(self.joint_names, self.parents, self.children):
            if parent not in placed:
                raise ValueError(f"joint {name!r}: its parent part {parent} comes after it in joint order")
            placed.add(child)
        if not np.isfinite(offsets).all():
            raise ValueError("joint offsets must be finite")
        hinge = np.isfinite(axes).all(axis=1)
        if (np.isfinite(axes).any(axis=1) & ~hinge).any():
            raise ValueError("a hinge axis row must be all finite (a hinge) or all NaN (a ball joint)")
        if hinge.any() and not np.allclose(np.linalg.norm(axes[hinge], axis=1), 1.0, atol=1e-9):
            raise ValueError("hinge axes must be unit vectors")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "hinge_axes", axes)
        for name in ("part_names", "joint_names", "parents", "children"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

    # --- the pose vector ---------------------------------------------------------------------------
    # Cached: forward kinematics and its derivative read these per call (the tracker, per residual
    # evaluation), and the tree is immutable.
    @cached_property
    def is_hinge(self) -> np.ndarray:
        """(J,) bool, read-only."""
        out = np.isfinite(self.hinge_axes).all(axis=1)
        out.setflags(write=False)
        return out

    @cached_property
    def joint_dof(self) -> tuple[int, ...]:
        return tuple(1 if h else 3 for h in self.is_hinge)

    @cached_property
    def n_dof(self) -> int:
        return 6 + sum(self.joint_dof)

    @property
    def hinge_names(self) -> tuple[str, ...]:
        return tuple(n for n, h in zip(self.joint_names, self.is_hinge) if h)

    def subtree(self, joint: str) -> tuple[int, ...]:
        """The parts ``joint`` moves: its child part and every part below it, sorted."""
        below = {self.children[self.joint_names.index(joint)]}
        for parent, child in zip(self.parents, self.children):  # parents come before their children
            if parent in below:
                below.add(child)
        return tuple(sorted(below))

    def dof_slices(self) -> dict[str, slice]:
        """``root_rotation``, ``root_translation`` and one entry per joint: its slice of the pose."""
        out = {"root_rotation": slice(0, 3), "root_translation": slice(3, 6)}
        i = 6
        for name, n in zip(self.joint_names, self.joint_dof):
            out[name] = slice(i, i + n)
            i += n
        return out

    def joint_slices(self) -> tuple[slice, ...]:
        """(J,) each joint's slice of the pose, in joint order (``dof_slices`` without the root's)."""
        return tuple(list(self.dof_slices().values())[2:])

    def dof_names(self) -> list[str]:
        """Names in pose-vector order, e.g. ``root.rx``, ``left_shoulder.ry``, ``left_elbow.flex``."""
        names = [f"root.r{c}" for c in "xyz"] + [f"root.t{c}" for c in "xyz"]
        for name, n in zip(self.joint_names, self.joint_dof):
            names += [f"{name}.r{c}" for c in "xyz"] if n == 3 else [f"{name}.flex"]
        return names

    # --- forward kinematics --------------------------------------------------------------------------
    def joint_rotations(self, poses: np.ndarray) -> np.ndarray:
        """poses: (F, n_dof) -> (F, J, 3, 3) joint rotations in their parents' frames."""
        return self._rotations(self._check_poses(poses))[:, 1:]

    def _rotations(self, poses: np.ndarray) -> np.ndarray:
        """(F, n_dof) -> (F, 1 + J, 3, 3): the root's rotation, then every joint's, from one batched
        rotation-vector conversion (the tracker runs forward kinematics per residual evaluation;
        one scipy call per joint was a quarter of its time)."""
        F, J = len(poses), len(self.joint_names)
        lay = self._dof_layout
        rotvecs = poses[:, lay.rotvec_index] * lay.rotvec_scale  # a hinge: its angle times its axis
        return Rotation.from_rotvec(rotvecs.reshape(-1, 3)).as_matrix().reshape(F, 1 + J, 3, 3)

    def forward(self, pose: np.ndarray) -> np.ndarray:
        """pose: (n_dof,) or (F, n_dof) -> (P, 4, 4) or (F, P, 4, 4) part-to-world motions."""
        pose = np.asarray(pose, dtype=np.float64)
        poses = self._check_poses(pose)
        T = np.zeros((len(poses), len(self.part_names), 4, 4))
        T[:, :, 3, 3] = 1.0
        R = self._rotations(poses)
        T[:, 0, :3, :3] = R[:, 0]
        T[:, 0, :3, 3] = poses[:, 3:6]
        Rj = R[:, 1:]
        for j, (parent, child) in enumerate(zip(self.parents, self.children)):
            Rp, tp = T[:, parent, :3, :3], T[:, parent, :3, 3]
            T[:, child, :3, :3] = Rp @ Rj[:, j]
            T[:, child, :3, 3] = tp + Rp @ self.offsets[j]
        return T[0] if pose.ndim == 1 else T

    def joint_centres(self, pose: np.ndarray) -> np.ndarray:
        """pose: (n_dof,) or (F, n_dof) -> (J, 3) or (F, J, 3) world joint centres (child origins)."""
        pose = np.asarray(pose, dtype=np.float64)
        out = self.forward(np.atleast_2d(pose))[:, list(self.children)][..., :3, 3]
        return out[0] if pose.ndim == 1 else out

    def world_hinge_axes(self, pose: np.ndarray) -> np.ndarray:
        """pose: (n_dof,) or (F, n_dof) -> (H, 3) or (F, H, 3) world axes of the hinges, in
        ``hinge_names`` order."""
        pose = np.asarray(pose, dtype=np.float64)
        hinges = np.flatnonzero(self.is_hinge)
        T = self.forward(np.atleast_2d(pose))
        parents = [self.parents[j] for j in hinges]
        out = np.einsum("fhij,hj->fhi", T[:, parents, :3, :3], self.hinge_axes[hinges])
        return out[0] if pose.ndim == 1 else out

    # --- derivatives ---------------------------------------------------------------------------------
    @cached_property
    def dof_parts(self) -> np.ndarray:
        """(P, n_dof) bool: DOF ``k`` moves part ``p`` (the root's 6 move every part, a joint's
        DOF move its child and the child's descendants)."""
        moves = np.zeros((len(self.part_names), self.n_dof), dtype=bool)
        moves[:, :6] = True
        # Parents come before their children in joint order, so one pass reaches every descendant.
        for j, sl in enumerate(list(self.dof_slices().values())[2:]):
            moves[self.children[j]] = moves[self.parents[j]]
            moves[self.children[j], sl] = True
        return moves

    def dof_screws(self, pose: np.ndarray, T: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World form of the pose derivative at ``pose`` (n_dof,); T: ``forward(pose)`` if known.

        Returns axes (n_dof, 3), centres (n_dof, 3) and is_translation (n_dof,) bool such that a
        point X fixed to a part moved by DOF k changes as ``dX/dθ_k = axes[k] x (X - centres[k])``
        (a rotation DOF) or ``axes[k]`` (a translation DOF). Why this form: for a rotation vector
        ``w`` of a joint whose child has world rotation ``A``, ``d(R(w) q)/dw = -R(w) [q]x J_r(w)``
        becomes ``-[X - c]x (A J_r(w))``, so the columns of ``A J_r(w)`` act as world rotation axes
        about the joint centre c; a hinge's axis is its world axis. No per-point matrices are needed.
        """
        pose = self._check_poses(pose)[0]
        T = self.forward(pose) if T is None else T
        axes = np.zeros((self.n_dof, 3))
        centres = np.zeros((self.n_dof, 3))
        trans = np.zeros(self.n_dof, dtype=bool)
        centres[0:3] = pose[3:6]
        axes[3:6] = np.eye(3)
        trans[3:6] = True
        lay = self._dof_layout
        # One batch of right Jacobians: the root's rotation and every ball joint's.
        Jr = right_jacobian(pose[lay.ball_dofs])  # (1 + B, 3, 3)
        axes[lay.ball_dofs] = np.swapaxes(T[lay.ball_parts, :3, :3] @ Jr, 1, 2)
        axes[lay.hinge_dofs] = np.einsum("hij,hj->hi", T[lay.hinge_parents, :3, :3], lay.hinge_axes)
        centres[6:] = T[lay.dof_child, :3, 3]
        return axes, centres, trans

    @cached_property
    def _dof_layout(self) -> _DofLayout:
        slices = self.joint_slices()
        ball = [j for j in range(len(slices)) if not self.is_hinge[j]]
        hinge = [j for j in range(len(slices)) if self.is_hinge[j]]
        return _DofLayout(
            ball_dofs=np.array([[0, 1, 2]] + [[slices[j].start + i for i in range(3)] for j in ball]),
            ball_parts=np.array([0] + [self.children[j] for j in ball]),
            hinge_dofs=np.array([slices[j].start for j in hinge], dtype=np.intp),
            hinge_parents=np.array([self.parents[j] for j in hinge], dtype=np.intp),
            hinge_axes=self.hinge_axes[hinge].reshape(-1, 3),
            dof_child=np.repeat(np.array(self.children, dtype=np.intp), self.joint_dof),
            rotvec_index=np.array(
                [[0, 1, 2]]
                + [[slices[j].start + (0 if self.is_hinge[j] else i) for i in range(3)] for j in range(len(slices))]
            ),
            rotvec_scale=np.concatenate([np.ones((1, 3)), np.where(self.is_hinge[:, None], self.hinge_axes, 1.0)]),
        )

    def point_jacobian(
        self,
        pose: np.ndarray,
        parts: np.ndarray,
        points: np.ndarray,
        dofs: np.ndarray | None = None,
        T: np.ndarray | None = None,
    ) -> np.ndarray:
        """d(world point)/d(pose DOF) of points fixed to parts.

        pose: (n_dof,); parts: (N,) part index of each point; points: (N, 3) their *world*
        positions at ``pose``; dofs: (k,) DOF indices to differentiate by (all if None);
        T: ``forward(pose)`` if the caller has it. Returns (N, 3, k); zero where a DOF does not
        move the point's part.
        """
        axes, centres, trans = self.dof_screws(pose, T)
        dofs = np.arange(self.n_dof) if dofs is None else np.asarray(dofs, dtype=np.intp)
        a = axes[dofs]  # (k, 3)
        # Rotation DOF: a x (X - c); translation DOF: a (its centre is unused: make X - c = 0 there).
        d = np.asarray(points, dtype=np.float64)[:, None, :] - centres[dofs]  # (N, k, 3)
        out = np.empty((len(d), 3, len(dofs)))
        out[:, 0] = a[:, 1] * d[..., 2] - a[:, 2] * d[..., 1]
        out[:, 1] = a[:, 2] * d[..., 0] - a[:, 0] * d[..., 2]
        out[:, 2] = a[:, 0] * d[..., 1] - a[:, 1] * d[..., 0]
        tr = np.flatnonzero(trans[dofs])
        out[:, :, tr] = a[tr].T
        out *= self.dof_parts[np.asarray(parts, dtype=np.intp)][:, None, dofs]
        return out

    def chain_gradients(
        self,
        pose: np.ndarray,
        parts: np.ndarray,
        points: np.ndarray,
        grads: np.ndarray,
        dofs: np.ndarray | None = None,
        T: np.ndarray | None = None,
    ) -> np.ndarray:
        """Rows ``g · dX/dθ_k``: a residual's derivative with respect to the pose, from its
        derivative ``g`` with respect to its point's world position.

        parts (m,), points (m, 3) world, grads (m, 3): one row each (points may repeat); dofs, T as
        in ``point_jacobian``. Returns (m, k), equal to ``einsum('mi,mik->mk', grads,
        point_jacobian(...))`` without its (m, 3, k) array: with ``u = X x g``, a rotation DOF
        gives ``g · (a x (X - c)) = u · a - g · (a x c)``, two (m, 3) x (3, k) products.
        """
        dofs = np.arange(self.n_dof) if dofs is None else np.asarray(dofs, dtype=np.intp)
        rot, lin = self.chain_operands(pose, dofs, T)
        X, g = np.asarray(points, dtype=np.float64), np.asarray(grads, dtype=np.float64)
        J = cross_rows(X, g) @ rot + g @ lin
        J *= self.dof_parts[:, dofs].astype(np.float64)[np.asarray(parts, dtype=np.intp)]  # (P, k) gathered by row
        return J

    def chain_operands(
        self, pose: np.ndarray, dofs: np.ndarray, T: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """rot, lin (3, k) contiguous: ``g · dX/dθ_k = (X x g) · rot[:, k] + g · lin[:, k]`` for a
        point X on a part DOF k moves (``chain_gradients``; compiled loops take them as they are)."""
        axes, centres, trans = self.dof_screws(pose, T)
        a, c = axes[dofs], np.where(trans[dofs, None], 0.0, centres[dofs])
        u = np.where(trans[dofs], 0.0, 1.0)  # 1 for a rotation DOF; a translation's row is g · a
        # Contiguous (3, k) right operands: numpy multiplies (m, 3) by a transposed view ~50x slower.
        rot = np.ascontiguousarray((a * u[:, None]).T)
        lin = np.ascontiguousarray(((1 - u)[:, None] * a - u[:, None] * cross_rows(a, c)).T)
        return rot, lin

    def _check_poses(self, pose: np.ndarray) -> np.ndarray:
        poses = np.atleast_2d(np.asarray(pose, dtype=np.float64))
        if poses.ndim != 2 or poses.shape[1] != self.n_dof:
            raise ValueError(f"pose has shape {np.shape(pose)}, expected (..., {self.n_dof})")
        return poses

    # --- plain values ----------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (hinge axes of ball joints as null)."""
        return {
            "part_names": list(self.part_names),
            "joints": [
                {
                    "name": name,
                    "parent": self.part_names[p],
                    "child": self.part_names[c],
                    "offset": self.offsets[j].tolist(),
                    "hinge_axis": self.hinge_axes[j].tolist() if self.is_hinge[j] else None,
                }
                for j, (name, p, c) in enumerate(zip(self.joint_names, self.parents, self.children))
            ],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> KinematicTree:
        """Inverse of :meth:`to_dict`; raises ValueError (naming the joint) on a malformed entry."""
        try:
            parts = [str(n) for n in d["part_names"]]
            joints = list(d["joints"])
            index = {n: i for i, n in enumerate(parts)}
            names, parents, children, offsets, axes = [], [], [], [], []
            for j in joints:
                names.append(str(j["name"]))
                parents.append(index[j["parent"]])
                children.append(index[j["child"]])
                offsets.append([float(v) for v in j["offset"]])
                axes.append([np.nan] * 3 if j["hinge_axis"] is None else [float(v) for v in j["hinge_axis"]])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"kinematic tree: malformed entry ({type(exc).__name__}: {exc})") from None
        return cls(tuple(parts), tuple(names), tuple(parents), tuple(children), np.array(offsets), np.array(axes))
