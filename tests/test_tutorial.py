"""docs/tutorial.md, followed as a new user would: its step commands, in order, in a fresh folder.

A step is the shell block right after a ``<!-- tutorial: step -->`` line. ``.venv/bin/kinehull``
lines run through ``kinehull.cli.main`` (in this process: the plugins load once);
``.venv/bin/python SCRIPT`` lines run the checkout's script in a subprocess. The tutorial must end
with a BVH file the studio's BVH parser reads and a comparison of two variants.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kinehull.cli import main
from kinehull.recording import rrd_lock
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


def run_line(line: str, capsys: pytest.CaptureFixture[str]) -> str:
    """Run one tutorial command in the current folder; its output (the test fails on an error)."""
    if line.startswith(KINEHULL):
        code = main(shlex.split(line[len(KINEHULL) :]))
        out = capsys.readouterr()
        assert code == 0, f"{line}\nexit {code}\n{out.out[-3000:]}\n{out.err[-3000:]}"
        return out.out
    script, *args = shlex.split(line[len(PYTHON) :])
    done = subprocess.run(
        [sys.executable, str(ROOT / script), *args], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, f"{line}\nexit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def test_following_the_tutorial_reaches_a_bvh_and_a_comparison(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    outputs = {line: run_line(line, capsys) for block in steps(PAGE.read_text()) for line in block}
    for rrd in tmp_path.glob("runs/**/*.rrd"):  # the rerun writers finish after their command
        rrd_lock.wait_until_written(rrd)

    bvh = parse_bvh(tmp_path / "runs/tutorial/mocap/artifacts/poses.bvh")
    assert len(bvh.joints) == 9 and bvh.names[0] == "torso"
    assert bvh.motion.shape[0] == 20 and np.isfinite(bvh.motion).all()
    assert bvh.frame_time == pytest.approx(1 / 30)
    assert (tmp_path / "runs/tutorial/mocap/artifacts/poses.trc").is_file()
    # The automatic start once folded the right knee back onto the thigh (178 deg where the truth is 0)
    metrics = json.loads((tmp_path / "runs/tutorial/mocap/artifacts/metrics.json").read_text())
    scalars = metrics["nodes"]["evaluate"]["metrics"]["scalars"]
    assert scalars["right_knee_angle_rmse_deg"] < 10 and scalars["hinge_angle_rmse_deg"] < 10, scalars

    compared = next(out for line, out in outputs.items() if " compare " in f" {line[len(KINEHULL) :]}")
    assert "all-at-once" in compared and "joint_position_mean_mm" in compared
    assert (tmp_path / "runs/tutorial/compare.rrd").stat().st_size > 0

    figures = sorted((tmp_path / "runs/tutorial/figures").glob("*.png"))
    shipped = sorted((ROOT / "docs/images/tutorial").glob("*.png"))
    assert [f.name for f in figures] == [f.name for f in shipped], "the figure script and the docs' pictures differ"
    for png in figures:
        assert png.stat().st_size < 150_000, f"{png.name}: keep the tutorial's pictures small"
