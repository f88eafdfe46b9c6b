"""Evaluator stage: the tracked model over every camera's image (drawn in rerun) and, per limb, how
much of it falls inside the silhouettes (a lost limb's points leave them; no ground truth needed)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

from kinehull.artifacts import BodyModel, Metrics, MultiViewSequence, PoseOverlay, Poses
from kinehull.geometry.camera import Camera
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.tracker.groups import limbs
from kinehull_plugins.tracker.model import evenly_spread


class MocapViewsParams(Params):
    points_per_part: int = Field(
        30, ge=1, description="evenly spread model points per part drawn and scored (the recording's size)"
    )


class MocapViews(Stage):
    """Per frame the model's parts (its points, coloured by part) and skeleton at the tracked pose,
    over each camera's image; per limb and frame the share of its points' projections, over all
    cameras, inside the silhouettes."""

    kind = "evaluator"
    name = "mocap-views"
    Params = MocapViewsParams
    inputs = {
        "poses": Port(Poses, "the tracked poses"),
        "model": Port(BodyModel, "the tracked body model (its parts' points)"),
        "sequence": Port(MultiViewSequence, "the tracked capture: its cameras, silhouettes and drawn images"),
    }
    outputs = {"overlay": Port(PoseOverlay), "metrics": Port(Metrics)}

    def run(self, ctx: Context, poses: Poses, model: BodyModel, sequence: MultiViewSequence) -> dict:
        if model.tree.part_names != poses.tree.part_names or model.tree.n_dof != poses.tree.n_dof:
            raise StageError(
                f"the model's parts {model.tree.part_names} ({model.tree.n_dof} DOF) are not the tracked "
                f"tree's {poses.tree.part_names} ({poses.tree.n_dof} DOF)"
            )
        if len(sequence) != len(poses):
            raise StageError(f"the sequence has {len(sequence)} frames, the poses {len(poses)}")
        n: int = self.params.points_per_part  # type: ignore[attr-defined]
        pick = [evenly_spread(len(x), n) for x in model.points]
        local = np.concatenate([x[i] for x, i in zip(model.points, pick)])
        part = np.repeat(np.arange(len(pick)), [len(i) for i in pick])
        T = poses.part_poses[:, part]  # (F, N, 4, 4)
        world = np.einsum("fnij,nj->fni", T[..., :3, :3], local) + T[..., :3, 3]
        inside = np.stack(
            [silhouette_hits(sequence.rig.cameras, sequence.frame(k).masks, world[k]) for k in range(len(poses))]
        )  # (F, N, C)
        groups = limbs(poses.tree)
        share = np.stack([inside[:, np.isin(part, g.parts)].mean(axis=(1, 2)) for g in groups], axis=1)  # (F, L)
        scalars = {f"silhouette_share_{g.name}": float(share[:, i].mean()) for i, g in enumerate(groups)}
        scalars["silhouette_share_min"] = float(share.min())
        names = [g.name for g in groups]
        # Drawn over the images where the wired sequence was drawn (a stage run outside a pipeline:
        # the mocap pipeline's source node).
        source = ctx.wiring.get("sequence", "source.sequence").replace(".", "/")
        overlay = PoseOverlay(
            source, sequence.rig, poses.frame_names, world, part, poses.bone_segments(), poses.joint_positions
        )
        arrays = {f"silhouette_share/{name}": share[:, i] for i, name in enumerate(names)}
        return {"overlay": overlay, "metrics": Metrics({"scalars": scalars, "limb_names": names}, arrays)}


def silhouette_hits(cameras: Sequence[Camera], masks: Sequence[np.ndarray], points: np.ndarray) -> np.ndarray:
    """cameras (C); masks (C) of (H_c, W_c) bool; points (N, 3) world -> (N, C) bool: the point projects
    inside the camera's image and its silhouette (the nearest pixel)."""
    out = np.zeros((len(points), len(cameras)), dtype=bool)
    for c, cam in enumerate(cameras):
        uv = cam.project(points)
        ok = cam.in_image(uv, margin=0.0)
        u, v = np.round(uv[ok]).astype(int).T
        out[ok, c] = masks[c][v, u]
    return out
