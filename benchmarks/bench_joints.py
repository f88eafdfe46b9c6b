"""Joint solver: accuracy on the studio's exact exercise motions (clean, noisy, 20% corrupted
frames) and the time of the plain and robust solves.

    .venv/bin/python benchmarks/bench_joints.py            # accuracy table (20 noise seeds) + timing rows
    .venv/bin/python benchmarks/bench_joints.py --quick    # 5 noise seeds

Per joint of the studio's 40-frame ``exercise:<joint>``: the true relative motions of its parent
and child (reference frame 0). "off" is the distance from the true centre to the fitted point
(ball) or to the fitted axis line (hinge), mm; "axis" the hinge axis error, degrees. Noise: each
part's motion turned by 0.2 deg and shifted by 1 mm (RMS) per frame. Corrupted: 8 of 40 frames of
the child's motion turned by ~17 deg and shifted by ~5 cm on top of that noise.
Timing rows: the robust solve, anchored to the plain one (ratio < 1: the robust one is slower).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_joints import angle_deg, off_line_mm, perturbed, rigid, studio_exercise  # noqa: E402

from kinehull_plugins.joints.solve import joint_fit, robust_joint_fit  # noqa: E402
from kinehull_plugins.studio.body import JOINT_NAMES  # noqa: E402


def accuracy(seeds: int) -> list[dict]:
    out = []
    for joint in JOINT_NAMES:
        M_A, M_B, centre, axis = studio_exercise(joint)
        clean = joint_fit(M_A, M_B, anchor=centre)
        offs, axes, ranks = [], [], set()
        for seed in range(seeds):
            rng = np.random.default_rng([seed, 11])
            fit = joint_fit(perturbed(M_A, rng, 0.2, 1.0), perturbed(M_B, rng, 0.2, 1.0), anchor=centre)
            offs.append(off_line_mm(fit, centre))
            ranks.add(fit.rank)
            if axis is not None and fit.axis is not None:
                axes.append(angle_deg(fit.axis, axis))
        rng = np.random.default_rng(3)
        A, B = perturbed(M_A, rng, 0.2, 1.0), perturbed(M_B, rng, 0.2, 1.0)
        bad = rng.choice(np.arange(1, len(A)), len(A) // 5, replace=False)
        turn = Rotation.from_rotvec(rng.normal(size=(len(bad), 3)) * 0.3).as_matrix()
        B[bad] = rigid(turn, rng.normal(size=(len(bad), 3)) * 0.05) @ B[bad]
        out.append(
            {
                "joint": joint,
                "rank": clean.rank,
                "s3/s1": clean.singular_values[2] / clean.singular_values[0],
                "exact off mm": off_line_mm(clean, centre),
                "exact axis deg": angle_deg(clean.axis, axis) if clean.axis is not None and axis is not None else None,
                "noisy ranks": sorted(ranks),
                "noisy off mm median": float(np.median(offs)),
                "noisy off mm max": max(offs),
                "noisy axis deg max": max(axes) if axes else None,
                "corrupt plain off mm": off_line_mm(joint_fit(A, B, anchor=centre), centre),
                "corrupt robust off mm": off_line_mm(robust_joint_fit(A, B, anchor=centre), centre),
            }
        )
    return out


def rows(quick: bool) -> list[dict]:
    M_A, M_B, _, _ = studio_exercise("left_shoulder")
    rounds = 5 if quick else 20
    plain, robust = [], []
    for _ in range(rounds):  # interleaved, medians
        t = time.perf_counter()
        joint_fit(M_A, M_B)
        plain.append(time.perf_counter() - t)
        t = time.perf_counter()
        robust_joint_fit(M_A, M_B)
        robust.append(time.perf_counter() - t)
    a, r = float(np.median(plain)), float(np.median(robust))
    return [
        {
            "stage": "joints/robust-svd",
            "size": f"{len(M_A)} frames",
            "time_s": r,
            "anchor": "joints/svd",
            "anchor_time_s": a,
            "ratio": a / r,
        }
    ]


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return "-" if v is None else str(v)


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    table = accuracy(5 if quick else 20)
    keys = list(table[0])
    print(" | ".join(keys))
    for row in table:
        print(" | ".join(_fmt(row[k]) for k in keys))
    print()
    for row in rows(quick):
        print(", ".join(f"{k}={_fmt(v)}" for k, v in row.items()))
