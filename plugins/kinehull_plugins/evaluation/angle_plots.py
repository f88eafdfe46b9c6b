"""Joint-angle curves of a tracked motion against the truth (the paper's Fig. 8), as data and as a PNG."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinehull.geometry.kinematics import KinematicTree
from kinehull.geometry.rigid import rotation_angle_deg
from kinehull_plugins.tracker.accuracy import wrap_angle_rad


@dataclass(frozen=True)
class JointAngles:
    """joint_names (J,); is_hinge (J,) bool; angle_deg (F, J): a ball joint's geodesic angle from
    the tree's zero pose (the model's reference: every joint rotation 0), a hinge's angle;
    components_deg (F, J, 3): a ball joint's rotation vector in degrees (its 3 DOF), NaN for hinges."""

    joint_names: tuple[str, ...]
    is_hinge: np.ndarray
    angle_deg: np.ndarray
    components_deg: np.ndarray


def joint_angles(tree: KinematicTree, poses: np.ndarray) -> JointAngles:
    """poses (F, n_dof) of ``tree`` -> their joint-angle curves."""
    poses = np.atleast_2d(poses)
    angle = rotation_angle_deg(tree.joint_rotations(poses))
    comp = np.full((len(poses), len(tree.joint_names), 3), np.nan)
    for j, sl in enumerate(list(tree.dof_slices().values())[2:]):
        if tree.is_hinge[j]:
            # signed (a hinge's angle, not its magnitude) and wrapped: a hinge spun by 2 pi is the same pose
            angle[:, j] = np.degrees(wrap_angle_rad(poses[:, sl.start]))
        else:
            comp[:, j] = np.degrees(poses[:, sl])
    return JointAngles(tree.joint_names, tree.is_hinge, angle, comp)


def recovered_joints(tree: KinematicTree, recoveries: Sequence[tuple[int, str]]) -> list[tuple[int, str]]:
    """(frame index, joint) for every joint of every limb in ``recoveries`` ((frame index, limb):
    a limb is named after its joint on the torso and holds the joints below it)."""
    out = []
    for k, limb in recoveries:
        if limb in tree.joint_names:  # the torso is no joint: no angle to mark
            below = tree.subtree(limb)
            out += [(k, name) for name, child in zip(tree.joint_names, tree.children) if child in below]
    return out


def plot_joint_angles(
    estimate: JointAngles,
    truth: JointAngles,
    path: Path,
    rmse_deg: np.ndarray | None = None,
    fps: float | None = None,
    marks: Sequence[tuple[int, str]] = (),
) -> Path:
    """One panel per joint, the estimate (solid) over the truth (dashed) against the frame (or the
    time, given ``fps``); ball joints also show their three rotation-vector components, thin.
    rmse_deg (J,): each joint's angle error, put in its panel's title. marks: (frame index, joint)
    pairs drawn as a vertical line in that joint's panel (the tracker's recoveries). Writes and
    returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    F, J = estimate.angle_deg.shape
    x = np.arange(F) / fps if fps else np.arange(F)
    cols = min(4, J)
    rows = -(-J // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.6 * rows), dpi=100, sharex=True, squeeze=False)
    for j, ax in enumerate(axes.flat):
        if j >= J:
            ax.set_visible(False)
            continue
        ax.plot(x, truth.angle_deg[:, j], "k--", lw=1.4, label="truth")
        ax.plot(x, estimate.angle_deg[:, j], color="tab:red", lw=1.4, label="estimate")
        if not estimate.is_hinge[j]:
            for c, colour in zip(range(3), ("tab:blue", "tab:green", "tab:purple")):
                label = f"r{'xyz'[c]} (truth dotted)"
                ax.plot(x, truth.components_deg[:, j, c], ":", color=colour, lw=0.8)
                ax.plot(x, estimate.components_deg[:, j, c], color=colour, lw=0.8, alpha=0.8, label=label)
        for k in sorted({k for k, joint in marks if joint == estimate.joint_names[j]}):
            ax.axvline(x[k], color="tab:orange", lw=1.0, ls="-.", label="recovered")
        kind = "hinge angle" if estimate.is_hinge[j] else "geodesic angle"
        title = f"{estimate.joint_names[j]}: {kind}" + (f", RMSE {rmse_deg[j]:.2f}" if rmse_deg is not None else "")
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)" if fps else "frame", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("degrees", fontsize=8)
    legend: dict[str, object] = {}  # every kind of line once (a ball joint's panel has most)
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(lab, h)
    labels = list(legend)
    fig.legend([legend[lab] for lab in labels], labels, loc="lower center", ncol=len(labels), fontsize=7, frameon=False)
    # Fixed margins, not tight_layout: that draws the figure once more (half the plot's time).
    fig.subplots_adjust(left=0.06, right=0.99, top=0.93, bottom=0.1 + 0.1 / rows, wspace=0.22, hspace=0.35)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
