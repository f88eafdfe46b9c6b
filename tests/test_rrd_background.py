"""The ``kinehull`` console command returns once run.mcap is complete and leaves its rerun writer
to finish run.rrd (holding the file's lock until then): the .rrd comes out whole, also when the
run replaces an earlier one (its folder is moved into place while the writer still writes)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import rerun.chunk

from kinehull.cli import main
from kinehull.recording import rrd_lock

pytestmark = pytest.mark.skipif(not rrd_lock.SUPPORTED, reason="no file locks: every run.rrd is finished in the run")

CONSOLE = "import sys; from kinehull.launch import main; sys.argv[0] = 'kinehull'; sys.exit(main())"
FAST = ["--set", "hull.resolution=24", "--set", "source.width=96", "--set", "source.height=72"]


def console(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CONSOLE, *argv], capture_output=True, text=True, timeout=300)


def summary(path: Path) -> str:
    return rerun.chunk.RrdReader(str(path)).stream().collect().summary()


def test_the_console_run_leaves_run_rrd_to_its_writer_and_it_comes_out_whole(tmp_path, capsys):
    out = tmp_path / "run"
    for _ in range(2):  # the second replaces the first: its folder moves while the writer writes
        done = console("run", "visual_hull", "--out", str(out), *FAST)
        assert done.returncode == 0, done.stderr
        assert "run.rrd: being finished by the rerun writer (pid" in done.stdout
        rrd_lock.wait_until_written(out / "run.rrd")
    assert "replaced the earlier run" in done.stdout
    assert main(["rrd", str(out), "--out", str(tmp_path / "rebuilt.rrd")]) == 0
    assert summary(out / "run.rrd") == summary(tmp_path / "rebuilt.rrd")
    assert not out.with_name("run.partial").exists()


def test_view_waits_for_the_writer_and_rrd_refuses_a_file_being_written(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "visual_hull", "--out", str(out), *FAST]) == 0
    fd = rrd_lock.hold(out / "run.rrd")  # as the writer process does while it finishes the file
    try:
        assert rrd_lock.being_written(out / "run.rrd")
        assert main(["rrd", str(out)]) == 2
        assert "still finishing it" in capsys.readouterr().err
    finally:
        rrd_lock.release(fd)
    assert not rrd_lock.being_written(out / "run.rrd")
    assert main(["view", str(out), "--print-only"]) == 0
