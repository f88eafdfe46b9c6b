"""Exporter stages for tracked poses: ``poses.json``, BVH and TRC (formats: docs/tracking.md)."""

from __future__ import annotations

import json

import numpy as np

from kinehull.artifacts import Poses
from kinehull.io.mocap_files import write_bvh, write_trc
from kinehull.metrics_files import strict_json
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.exporters.filenames import artifact_filename


class PosesJsonParams(Params):
    filename: str = artifact_filename("poses.json")


class PosesJson(Stage):
    """Writes frames, world joint positions per joint and the pose vector per DOF (metres, radians, Z up)."""

    kind = "exporter"
    name = "poses-json"
    Params = PosesJsonParams
    inputs = {"poses": Port(Poses)}
    outputs: dict = {}

    def run(self, ctx: Context, poses: Poses) -> dict:
        # strict JSON: a frame without a pose is null, not the NaN token most readers reject
        text = json.dumps(strict_json(poses.to_json()), indent=1, allow_nan=False)
        (ctx.artifact_dir / self.params.filename).write_text(text)  # type: ignore[attr-defined]
        return {}


class BvhParams(Params):
    filename: str = artifact_filename("poses.bvh")


class PosesBvh(Stage):
    """Writes the model's skeleton (its bone offsets) and every frame's joint rotations as BVH (Y up, cm)."""

    kind = "exporter"
    name = "bvh"
    Params = BvhParams
    inputs = {"poses": Port(Poses)}
    outputs: dict = {}

    def run(self, ctx: Context, poses: Poses) -> dict:
        path = ctx.artifact_dir / self.params.filename  # type: ignore[attr-defined]
        if not np.isfinite(poses.params).all(axis=1).any():
            raise StageError("no frame has a pose (the subject out of view throughout): no BVH written")
        params, held = held_poses(poses.params)
        if held.any():
            where = ", ".join(poses.frame_names[k] for k in np.flatnonzero(held)[:10])
            ctx.warn(
                f"BVH has no missing value: {int(held.sum())} frame(s) without a pose hold the nearest pose ({where})"
            )
        write_bvh(path, poses.tree, params, poses.fps or 30.0, poses.ends)
        return {}


def held_poses(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """params (F, n) with NaN rows (frames without a pose), at least one row finite -> the same with
    each such row the last earlier pose (the first pose before any), and which rows were filled (F,)."""
    held = ~np.isfinite(params).all(axis=1)
    good = np.flatnonzero(~held)
    source = good[np.clip(np.searchsorted(good, np.arange(len(params)), side="right") - 1, 0, None)]
    return params[source], held


class TrcParams(Params):
    filename: str = artifact_filename("poses.trc")


def trc_markers(poses: Poses) -> tuple[list[str], np.ndarray]:
    """Marker names and (F, M, 3) world positions: ``root`` (the root part's origin), every joint
    centre, and ``<part>_tip`` for each leaf part with a tip."""
    leaves, tips = poses.end_positions()
    names = ["root", *poses.tree.joint_names, *(f"{poses.tree.part_names[p]}_tip" for p in leaves)]
    X = np.concatenate([poses.params[:, None, 3:6], poses.joint_positions, tips], axis=1)
    return names, X


class PosesTrc(Stage):
    """Writes joint positions as a TRC marker table (OpenSim / Pose2Sim; metres, Y up)."""

    kind = "exporter"
    name = "trc"
    Params = TrcParams
    inputs = {"poses": Port(Poses)}
    outputs: dict = {}

    def run(self, ctx: Context, poses: Poses) -> dict:
        names, X = trc_markers(poses)
        write_trc(ctx.artifact_dir / self.params.filename, names, X, poses.fps or 30.0)  # type: ignore[attr-defined]
        return {}
