"""Run folders: an earlier run is replaced only by a complete new one, one writer at a time, and
a studio capture is replaced whole."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from kinehull.cli import main
from kinehull.recording.mcap_store import read_run
from kinehull.rundir import RunDirError, claim_run_dir

FAST = ["--set", "hull.resolution=16", "--set", "source.width=64", "--set", "source.height=48"]


def digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
    }


@pytest.fixture
def earlier(tmp_path) -> Path:
    out = tmp_path / "run"
    assert main(["run", "visual_hull", "--out", str(out), *FAST]) == 0
    return out


def test_a_failing_run_leaves_the_earlier_run_untouched(earlier, capsys):
    before = digest(earlier)
    code = main(["run", "visual_hull", "--out", str(earlier), *FAST, "--set", "source.motion=bvh:/nowhere.bvh"])
    err = capsys.readouterr().err
    assert code == 1
    assert digest(earlier) == before
    partial = earlier.with_name("run.partial")
    assert f"recorded up to the failure is in {partial}; the earlier run in {earlier} is kept" in err
    assert read_run(partial / "run.mcap").nodes["source"]["status"] == "failed"  # the failure itself is readable


def test_a_complete_run_replaces_the_earlier_one_and_says_so(earlier, capsys):
    (earlier / "notes.txt").write_text("mine")
    old_id = read_run(earlier / "run.mcap").run["run_id"]
    assert main(["run", "visual_hull", "--out", str(earlier), *FAST]) == 0
    out = capsys.readouterr().out
    assert f"replaced the earlier run in {earlier}" in out
    assert read_run(earlier / "run.mcap").run["run_id"] != old_id
    assert (earlier / "notes.txt").read_text() == "mine"  # not a run's file: carried over
    assert not earlier.with_name("run.partial").exists()
    assert sorted(p.name for p in earlier.parent.iterdir() if not p.name.startswith(".")) == ["run"]


def test_a_second_run_into_a_locked_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    with claim_run_dir(out, log=lambda s: None):
        code = main(["run", "visual_hull", "--out", str(out), *FAST])
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err
        assert f"another kinehull run (pid {os.getpid()}) is writing here" in err
        with pytest.raises(RunDirError, match="another kinehull run"), claim_run_dir(out, log=lambda s: None):
            pass
    assert main(["run", "visual_hull", "--out", str(out), *FAST]) == 0  # the lock went with the first run


def test_the_lock_holds_across_processes(tmp_path, capsys):
    out = tmp_path / "run"
    ready = tmp_path / "ready"
    holder = textwrap.dedent(
        f"""
        import time
        from pathlib import Path
        from kinehull.rundir import claim_run_dir
        with claim_run_dir(Path({str(out)!r}), log=lambda s: None):
            Path({str(ready)!r}).write_text("1")
            time.sleep(30)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", holder])
    try:
        deadline = time.monotonic() + 30
        while not ready.exists():
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)
        assert main(["run", "visual_hull", "--out", str(out), *FAST]) == 2
        assert f"pid {proc.pid}" in capsys.readouterr().err
    finally:
        proc.kill()
        proc.wait()
    assert main(["run", "visual_hull", "--out", str(out), *FAST]) == 0  # a dead holder's lock is gone


def test_studio_render_force_replaces_the_capture_whole(tmp_path, capsys):
    cap = tmp_path / "cap"
    argv = ["studio", "render", "--motion", "turntable", "--cameras", "3", "--width", "32", "--height", "24"]
    assert main([*argv, "--frames", "3", "--out", str(cap)]) == 0
    assert main([*argv, "--frames", "2", "--out", str(cap)]) == 2  # no --force: refused, untouched
    assert len(list((cap / "images" / "00").iterdir())) == 3
    assert main([*argv, "--frames", "2", "--out", str(cap), "--force"]) == 0
    assert sorted(p.name for p in (cap / "images" / "00").iterdir()) == ["000000.png", "000001.png"]
    assert not cap.with_name("cap.partial").exists()


def test_rrd_rebuilds_beside_and_never_over_a_run_file(earlier, tmp_path, capsys):
    mcap_before = (earlier / "run.mcap").read_bytes()
    assert main(["rrd", str(earlier), "--out", str(tmp_path / "copy.rrd")]) == 0
    assert (tmp_path / "copy.rrd").stat().st_size > 0
    assert main(["rrd", str(earlier), "--out", str(tmp_path / "copy.rrd")]) == 2  # exists: not this run's
    assert main(["rrd", str(earlier)]) == 0  # its own run.rrd may be rebuilt
    assert (earlier / "run.mcap").read_bytes() == mcap_before
    assert not list(tmp_path.glob(".*.partial"))


def test_review_explains_a_run_without_any_node(tmp_path, capsys):
    from kinehull.recording.mcap_store import McapRecorder

    recorder = McapRecorder(tmp_path / "run.mcap", {"pipeline": "p", "started": "then", "run_id": "1"})
    recorder.close("failed")
    assert main(["review", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "status failed" in out and "no node recorded: the run stopped before its first node finished" in out
