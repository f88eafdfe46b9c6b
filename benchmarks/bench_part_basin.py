"""Is the EM's limb motion a wrong basin of the objective, or its minimum? For a joint-pipeline run
of a studio exercise (``kinehull run joint``, or the run ``bench_em_convergence.py`` prints): per
frame t, the moving part's rotation error against the truth (degrees), and the error (Eq. 5-6,
summed over the part's reference-frame CSPs) of its CSPs moved into frame t by the EM's motion and
by the true one, with colour and silhouette and the silhouette alone; for the CSPs the EM labelled
the part, and for those of them truly on it.

A ratio true / EM above 1 says the EM's motion fits those CSPs better than the truth: no optimiser
would leave it, and the fault is in the CSPs (labels, positions), not the search.

    .venv/bin/python benchmarks/bench_part_basin.py RUN
"""

from __future__ import annotations

import argparse

import numpy as np

import kinehull
from kinehull_plugins.aligner.error_model import ErrorOptions
from kinehull_plugins.evaluation import motion_errors
from kinehull_plugins.evaluation.articulated_plugin import true_csp_parts
from kinehull_plugins.evaluation.plugin import studio_truth
from kinehull_plugins.segmentation.inputs import frame_inputs
from kinehull_plugins.segmentation.point_error import motion_point_errors

MOVING = 1  # the joint pipeline's part of the limb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="a joint-pipeline run directory of a studio exercise")
    run = kinehull.open_run(ap.parse_args().run)
    gt = run.output("source", "ground_truth")
    points, sequence = run.output("csp", "points"), run.output("source", "sequence")
    seg, motions = run.output("em", "segmentation"), run.output("em", "motions")
    truth = studio_truth(gt)  # type: ignore[arg-type]
    ref = motions.reference_frame
    true = truth.relative_motions(truth.moving_parts()[0], ref)
    est = motions.poses[MOVING]
    csps, frames = frame_inputs(points, sequence)
    labelled = seg.labels[ref] == MOVING
    on_limb = np.isin(true_csp_parts(gt, points)[ref], truth.moving_parts())
    print(
        f"frame {ref}: {int(labelled.sum())} CSPs labelled the limb, {int((labelled & on_limb).sum())} of them "
        f"on it; {int(on_limb.sum())} on it in all"
    )
    sets = {"labelled": np.flatnonzero(labelled), "labelled and on it": np.flatnonzero(labelled & on_limb)}
    rot, _ = motion_errors(est, true)
    print("frame  rot err deg  " + "  ".join(f"{n}: true/EM full, sil" for n in sets))
    for t in range(len(frames)):
        if t == ref:
            continue
        cells = []
        for keep in sets.values():
            part = csps[ref].subset(keep)
            ratios = []
            for options in (ErrorOptions(), ErrorOptions(use_color=False)):
                e_true = np.nansum(motion_point_errors(part, frames[ref], frames[t], true[t], options))
                e_est = np.nansum(motion_point_errors(part, frames[ref], frames[t], est[t], options))
                ratios.append(e_true / max(e_est, 1e-12))
            cells.append(f"{ratios[0]:6.2f} {ratios[1]:7.2f}")
        print(f"{t:5d}  {rot[t]:11.0f}  " + "        ".join(cells), flush=True)


if __name__ == "__main__":
    main()
