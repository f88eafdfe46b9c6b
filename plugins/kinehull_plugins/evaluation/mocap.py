"""Evaluator stage: tracked poses against the studio's ground truth (joint positions, joint angles)."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from kinehull.artifacts import GroundTruth, Metrics, Poses
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.evaluation.angle_plots import JointAngles, joint_angles, plot_joint_angles, recovered_joints
from kinehull_plugins.evaluation.plugin import studio_truth
from kinehull_plugins.tracker.accuracy import hinge_signs, pose_accuracy


class MocapEvalParams(Params):
    plot: str = Field(
        "joint_angles.png",
        description="PNG of every joint's angle, estimate against truth, in the run's artifacts/ (the paper's "
        "Fig. 8; written when there is ground truth); '' for none",
    )


class MocapEvaluator(Stage):
    """Joint position error (mm) and joint angle error (deg) per joint and frame against the studio's
    truth; the joint-angle curves of both (arrays, drawn in rerun, and a PNG)."""

    kind = "evaluator"
    name = "mocap"
    Params = MocapEvalParams
    inputs = {
        "poses": Port(Poses),
        "ground_truth": Port(GroundTruth, "without it only the fit errors are reported", optional=True),
    }
    outputs = {"metrics": Port(Metrics)}

    def run(self, ctx: Context, poses: Poses, ground_truth: GroundTruth | None = None) -> dict:
        fit = {f"fit_error_{n}": float(np.nanmean(poses.limb_error[:, i])) for i, n in enumerate(poses.limb_names)}
        if ground_truth is None:
            ctx.warn("no ground truth (a capture without ground_truth/): only the trackers' fit errors")
            return {"metrics": Metrics({"scalars": fit}, {"limb_error": poses.limb_error})}
        truth = studio_truth(ground_truth)
        if len(truth) != len(poses):
            raise StageError(f"ground truth has {len(truth)} frames, the poses {len(poses)}")
        try:
            acc = pose_accuracy(poses.tree, poses.params, truth.tree, truth.joint_params)
        except ValueError as exc:
            raise StageError(str(exc)) from None
        per_joint = {f"{n}_position_mm": float(v) for n, v in zip(acc.joint_names, acc.position_mean_mm)}
        per_joint |= {f"{n}_angle_rmse_deg": float(v) for n, v in zip(acc.joint_names, acc.angle_rmse_deg)}
        arrays = {"position_mm": acc.position_mm, "angle_deg": acc.angle_deg, "limb_error": poses.limb_error}
        # the estimate's hinges in the truth's sense (a model's hinge axis may point either way)
        signed = poses.params * hinge_signs(poses.tree, truth.tree)
        estimate, true = joint_angles(poses.tree, signed), joint_angles(truth.tree, truth.joint_params)
        arrays |= angle_curves(estimate, "estimate") | angle_curves(true, "truth")
        plot: str = self.params.plot  # type: ignore[attr-defined]
        if plot:
            marks = recovered_joints(poses.tree, poses.recoveries)
            plot_joint_angles(estimate, true, ctx.artifact_dir / plot, acc.angle_rmse_deg, poses.fps, marks)
        meta = {
            "scalars": acc.scalars() | per_joint | fit,
            "joint_names": list(acc.joint_names),
            "table": accuracy_table(acc.joint_names, acc.position_mean_mm, acc.angle_rmse_deg),
        }
        return {"metrics": Metrics(meta, arrays)}


def angle_curves(angles: JointAngles, which: str) -> dict[str, np.ndarray]:
    """Per joint its (F,) angle curve, named ``joint_angle/<joint>/<which>``: Metrics draws each as a
    time series, so a joint's estimate and truth share one plot in rerun."""
    return {f"joint_angle/{n}/{which}": angles.angle_deg[:, j] for j, n in enumerate(angles.joint_names)}


def accuracy_table(names: tuple[str, ...] | list[str], position_mm: np.ndarray, angle_deg: np.ndarray) -> str:
    """Markdown: per joint the mean position error (mm) and the angle RMSE (deg), then the means."""
    rows = ["| joint | position error mm | angle RMSE deg |", "|---|---:|---:|"]
    rows += [f"| {n} | {p:.1f} | {a:.2f} |" for n, p, a in zip(names, position_mm, angle_deg)]
    rows.append(f"| mean | {np.nanmean(position_mm):.1f} | {np.nanmean(angle_deg):.2f} |")
    return "\n".join(rows)
