"""docs/tutorial.md, followed as a new user would: its step commands, in order, in a fresh folder.

A step is the shell block right after a ``<!-- tutorial: step -->`` line. The page runs as the docs
test runs every page (tests/docs_runner.py, in one folder, once per test session): its steps as
written (``.venv/bin/kinehull`` lines through ``kinehull.cli.main``, in this process;
``.venv/bin/python SCRIPT`` lines as the checkout's script in a subprocess), its other blocks at
small settings. The tutorial must end with a BVH file the studio's BVH parser reads and a
comparison of two variants.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import docs_runner as dr
import numpy as np
import pytest
from test_docs_examples import outcome

from kinehull_plugins.studio.bvh import parse_bvh

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "tutorial.md"
STEP = "<!-- tutorial: step -->"
KINEHULL, PYTHON = ".venv/bin/kinehull ", ".venv/bin/python "


def steps(text: str) -> list[list[str]]:
    """The command lines of each step block of the page, in order."""
    out = []
    for block in re.findall(re.escape(STEP) + r"\s*\n```(?:bash|sh)\n(.*?)```", text, flags=re.S):
        lines = [line.strip() for line in re.sub(r"\\\n\s*", " ", block).splitlines()]
        out.append([line for line in lines if line and not line.startswith("#")])
    return out


def test_the_tutorial_has_its_steps():
    found = steps(PAGE.read_text())
    assert len(found) >= 7, "the step marker or the block extractor lost the tutorial's steps"
    assert all(line.startswith((KINEHULL, PYTHON)) for block in found for line in block)


def test_following_the_tutorial_reaches_a_bvh_and_a_comparison(docs_pages):
    for block in [b for b in dr.ALL if b.page == PAGE]:  # every block, in order, as the docs test runs them
        result = outcome(block)
        if block.marker == "tutorial step" and result.error is not None:
            raise result.error
    session = docs_pages[PAGE]
    tmp_path = session.folder
    dr.wait_for_recordings(tmp_path)  # the rerun writers finish after their command

    bvh = parse_bvh(tmp_path / "runs/tutorial/mocap/artifacts/poses.bvh")
    assert len(bvh.joints) == 9 and bvh.names[0] == "torso"
    assert bvh.motion.shape[0] == 20 and np.isfinite(bvh.motion).all()
    assert bvh.frame_time == pytest.approx(1 / 30)
    assert (tmp_path / "runs/tutorial/mocap/artifacts/poses.trc").is_file()
    # The automatic start once folded the right knee back onto the thigh (178 deg where the truth is 0)
    metrics = json.loads((tmp_path / "runs/tutorial/mocap/artifacts/metrics.json").read_text())
    scalars = metrics["nodes"]["evaluate"]["metrics"]["scalars"]
    assert scalars["right_knee_angle_rmse_deg"] < 10 and scalars["hinge_angle_rmse_deg"] < 10, scalars

    compared = next(out for out in session.printed if "joint_position_mean_mm" in out and "all-at-once" in out)
    assert "all-at-once" in compared and "joint_position_mean_mm" in compared
    assert (tmp_path / "runs/tutorial/compare.rrd").stat().st_size > 0

    figures = sorted((tmp_path / "runs/tutorial/figures").glob("*.png"))
    shipped = sorted((ROOT / "docs/images/tutorial").glob("*.png"))
    assert [f.name for f in figures] == [f.name for f in shipped], "the figure script and the docs' pictures differ"
    for png in figures:
        assert png.stat().st_size < 150_000, f"{png.name}: keep the tutorial's pictures small"
