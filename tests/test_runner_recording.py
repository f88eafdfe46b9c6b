"""Running, recording (MCAP + rerun), review and replay."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun.chunk

from kinehull.io.ply import read_ply_vertices
from kinehull.pipeline import load_pipeline
from kinehull.recording.mcap_store import read_run
from kinehull.recording.rrd_convert import mcap_to_rrd
from kinehull.review import replay, review_text
from kinehull.runner import RunError, run_pipeline


@pytest.fixture
def toy_run(registry, toy_pipeline_file, tmp_path):
    pipeline, _ = load_pipeline(toy_pipeline_file, registry)
    out = tmp_path / "run"
    result = run_pipeline(pipeline, out, registry, log=lambda s: None)
    return pipeline, out, result


def rrd_summary(path: Path) -> str:
    """One line per entity (and static/temporal part) of a rerun recording."""
    return rerun.chunk.RrdReader(str(path)).stream().collect().summary()


def test_run_directory_holds_recordings_pipeline_and_artifacts(toy_run):
    pipeline, out, result = toy_run
    assert {p.name for p in out.iterdir()} == {"run.mcap", "run.rrd", "pipeline.toml", "artifacts"}
    assert (out / "pipeline.toml").read_text() == pipeline.to_toml()
    verts = read_ply_vertices(out / "artifacts" / "hull.ply")
    hull = result.output("hull", "hull")
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    assert np.all(lo >= hull.origin - hull.voxel_size) and len(verts) > 100
    assert (hi - lo).max() == pytest.approx(0.8, abs=3 * hull.voxel_size)  # the 0.4 m sphere


def test_mcap_has_one_channel_per_output_and_reads_back_bit_for_bit(toy_run):
    _, out, result = toy_run
    rec = read_run(out / "run.mcap")
    assert rec.status == "ok" and not rec.truncated
    assert set(rec.channels) == {"/source/sequence", "/hull/hull", "/volume/metrics"}
    for topic, meta in rec.channels.items():
        original = result.output(meta["node"], meta["port"])
        back = rec.output(meta["node"], meta["port"])
        assert type(back) is type(original) and back.same_as(original), topic
    assert rec.nodes["hull"]["params"]["resolution"] == 24
    assert rec.nodes["hull"]["wall_s"] > 0 and rec.nodes["hull"]["peak_mb"] > 0
    assert "numpy" in rec.run["packages"] and rec.run["pipeline_toml"].startswith("[pipeline]")


def test_sequence_recorded_without_one_of_its_views_is_refused(toy_run):
    _, _, result = toy_run
    seq = result.output("source", "sequence")
    records = [r for r in seq.to_records() if (r[0].get("frame"), r[0].get("camera")) != (1, 2)]
    with pytest.raises(ValueError, match="lacks some views of frame 1"):
        type(seq).from_records(records)


def test_rerun_recording_is_readable_with_an_entity_tree_per_node(toy_run):
    _, out, _ = toy_run
    summary = rrd_summary(out / "run.rrd")
    for entity in ("/source/sequence/cameras/00", "/source/sequence/cameras/00/image", "/hull/hull", "/volume", "/run"):
        assert f"{entity} " in summary, entity
    assert "Pinhole:image_from_camera" in summary and "Boxes3D:centers" in summary
    assert "timelines=['frame'" in summary


def test_kinehull_rrd_rebuilds_the_same_rerun_recording_from_the_mcap(toy_run, tmp_path):
    from kinehull.cli import main

    _, out, _ = toy_run
    assert main(["rrd", str(out), "--out", str(tmp_path / "again.rrd")]) == 0
    assert rrd_summary(tmp_path / "again.rrd") == rrd_summary(out / "run.rrd")
    assert main(["rrd", str(tmp_path)]) == 2  # no run.mcap there


@pytest.mark.parametrize(("command", "starts"), [("run", True), ("demo", True), ("review", False)])
def test_console_script_starts_the_rerun_writer_first_for_recording_commands(monkeypatch, command, starts):
    import kinehull.cli
    from kinehull import launch
    from kinehull.recording import rrd_process

    started, background = [], []
    monkeypatch.setattr(rrd_process, "prestart", lambda: started.append(True))
    monkeypatch.setattr(rrd_process, "finish_in_background", lambda: background.append(True))
    monkeypatch.setattr(kinehull.cli, "main", lambda: 0)
    monkeypatch.setattr("sys.argv", ["kinehull", command])
    assert launch.main() == 0 and bool(started) == starts
    assert bool(background) == starts  # a one-shot recording command leaves run.rrd to its writer


def test_a_dead_rerun_writer_process_fails_the_run_but_not_the_mcap(registry, toy_pipeline_file, tmp_path, monkeypatch):
    from kinehull.recording import rrd_process
    from kinehull.recording.writer import RecordingError

    dead = rrd_process.RrdWriter()
    dead._proc.kill()
    dead._proc.wait()
    monkeypatch.setattr(rrd_process, "acquire", lambda: dead)
    pipeline, _ = load_pipeline(toy_pipeline_file, registry)
    with pytest.raises(RecordingError, match=r"rerun writer process .* exited.*rebuild run.rrd with: kinehull rrd"):
        run_pipeline(pipeline, tmp_path / "r", registry, log=lambda s: None)
    rec = read_run(tmp_path / "r" / "run.mcap")
    assert rec.status == "ok" and all(n["status"] == "ok" for n in rec.nodes.values())


def test_review_prints_every_node_and_metrics(toy_run):
    _, out, _ = toy_run
    text = review_text(out)
    for needle in ("source/toy-spheres", "hull/voxel-carving", "resolution=24", "voxels of 24x", "volume_l"):
        assert needle in text


def test_replay_without_overrides_reproduces_outputs_exactly(registry, toy_run, tmp_path):
    _, out, _ = toy_run
    replay(out, "hull", tmp_path / "again", registry)
    a, b = read_run(out / "run.mcap"), read_run(tmp_path / "again" / "run.mcap")
    assert set(a.channels) == set(b.channels)
    for topic in a.channels:
        assert a.payloads(topic) == b.payloads(topic), topic
    assert b.nodes["source"]["status"] == "replayed" and b.nodes["hull"]["status"] == "ok"
    assert b.run["replayed_from"] == str(out)


def test_replay_with_override_changes_only_downstream(registry, toy_run, tmp_path):
    _, out, _ = toy_run
    result, _ = replay(out, "hull", tmp_path / "r2", registry, ["hull.resolution=12"])
    assert result.output("hull", "hull").occupancy.shape[0] <= 13
    a, b = read_run(out / "run.mcap"), read_run(tmp_path / "r2" / "run.mcap")
    assert a.payloads("/source/sequence") == b.payloads("/source/sequence")
    assert a.payloads("/hull/hull") != b.payloads("/hull/hull")
    with pytest.raises(ValueError, match="no such node"):
        replay(out, "nope", tmp_path / "r3", registry)


def test_failing_stage_names_node_and_keeps_the_recording(registry, toy_pipeline_file, tmp_path):
    pipeline, _ = load_pipeline(toy_pipeline_file, registry, ["volume.plugin=toy-fail", "volume.message=disk on fire"])
    with pytest.raises(RunError, match=r"node 'volume' \(evaluator/toy-fail\) failed: ValueError: disk on fire"):
        run_pipeline(pipeline, tmp_path / "failed", registry, log=lambda s: None)
    rec = read_run(tmp_path / "failed" / "run.mcap")
    assert rec.status == "failed"
    assert rec.nodes["hull"]["status"] == "ok" and rec.nodes["volume"]["status"] == "failed"
    assert "disk on fire" in rec.nodes["volume"]["error"]
    assert rec.output("hull", "hull").occupancy.any()
    text = review_text(tmp_path / "failed")
    assert "failed" in text and "disk on fire" in text
    summary = rrd_summary(tmp_path / "failed" / "run.rrd")
    assert "/hull/hull " in summary and "/volume " in summary  # the failed node's card holds its error


def test_killed_run_reads_up_to_the_last_finished_node(toy_run, tmp_path):
    """A process killed mid-run leaves a file without summary: cut one after the hull node."""
    _, out, _ = toy_run
    data = (out / "run.mcap").read_bytes()
    rec_full = read_run(out / "run.mcap")
    # Find the smallest prefix that still holds the hull node's metadata: everything after it is lost.
    cut = tmp_path / "cut.mcap"
    lo, hi = 0, len(data)
    while hi - lo > 64:
        mid = (lo + hi) // 2
        cut.write_bytes(data[:mid])
        if "hull" in read_run(cut).nodes:
            hi = mid
        else:
            lo = mid
    cut.write_bytes(data[: hi + 10])
    rec = read_run(cut)
    assert rec.truncated and rec.status == "incomplete"
    assert set(rec.nodes) == {"source", "hull"}
    assert rec.output("hull", "hull").same_as(rec_full.output("hull", "hull"))
    with pytest.raises(KeyError, match="did not run"):
        rec.output("volume", "metrics")
    mcap_to_rrd(cut, tmp_path / "cut.rrd")
    summary = rrd_summary(tmp_path / "cut.rrd")
    assert "/hull/hull " in summary and "/volume " not in summary


KILLED_RUN = """
import os, signal, sys, time
sys.path.insert(0, {tests!r})
import toy_plugins
from pathlib import Path
from kinehull.pipeline import load_pipeline
from kinehull.registry import load_registry
from kinehull.recording import rrd_process
from kinehull.runner import run_pipeline

told = []
advance = rrd_process.RrdWriter.advance

def advance_and_note(self, end, modules):
    advance(self, end, modules)
    told.append(end)

def killed(self, ctx, hull):
    while len(told) < 2:  # the recorder thread wrote the hull node and told the writer process
        time.sleep(0.01)
    os.kill(os.getpid(), signal.SIGKILL)


rrd_process.RrdWriter.advance = advance_and_note


toy_plugins.Volume.run = killed
registry = load_registry((toy_plugins,))
pipeline, _ = load_pipeline(Path({pipeline!r}), registry)
run_pipeline(pipeline, Path({out!r}), registry, log=lambda s: None)
"""


def test_a_killed_process_leaves_both_recordings_readable_up_to_the_last_node(toy_pipeline_file, tmp_path):
    """SIGKILL mid-run: the MCAP reads up to the hull node, and the writer process, seeing its
    parent gone, finishes the .rrd with what it was told about."""
    import subprocess
    import sys

    out = tmp_path / "killed"
    script = KILLED_RUN.format(tests=str(Path(__file__).parent), pipeline=str(toy_pipeline_file), out=str(out))
    # run() returns once the pipes close: the orphaned writer holds the inherited stderr until it exits.
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == -9, proc.stderr.decode()
    rec = read_run(out / "run.mcap")
    assert rec.truncated and set(rec.nodes) == {"source", "hull"}
    summary = rrd_summary(out / "run.rrd")
    assert "/hull/hull " in summary and "/source/sequence/cameras/00/image " in summary


def test_a_writer_process_dying_mid_run_fails_the_run_but_not_the_mcap(
    registry, toy_pipeline_file, tmp_path, monkeypatch
):
    from kinehull.recording import rrd_process
    from kinehull.recording.writer import RecordingError

    advance = rrd_process.RrdWriter.advance

    def die_first(self, end, modules):
        self._proc.kill()
        self._proc.wait()
        advance(self, end, modules)

    monkeypatch.setattr(rrd_process.RrdWriter, "advance", die_first)
    pipeline, _ = load_pipeline(toy_pipeline_file, registry)
    with pytest.raises(RecordingError, match=r"exited.*run.mcap is complete"):
        run_pipeline(pipeline, tmp_path / "r", registry, log=lambda s: None)
    rec = read_run(tmp_path / "r" / "run.mcap")
    assert rec.status == "ok" and set(rec.nodes) == {"source", "hull", "volume", "export"}


def test_an_output_the_writer_cannot_draw_is_a_warning_and_the_rest_is_drawn(registry, tmp_path):
    from kinehull.pipeline import build_pipeline

    raw = {
        "nodes": {
            "src": {"kind": "source", "plugin": "toy-spheres", "params": {"frames": 1}},
            "hull": {"kind": "hull", "plugin": "voxel-carving", "inputs": {"sequence": "src.sequence"}},
            "odd": {"kind": "evaluator", "plugin": "toy-undrawable", "inputs": {"hull": "hull.hull"}},
            "vol": {"kind": "evaluator", "plugin": "toy-volume", "inputs": {"hull": "hull.hull"}},
        }
    }
    logged: list[str] = []
    run_pipeline(build_pipeline(raw, registry), tmp_path / "r", registry, log=logged.append)
    assert any("node 'odd'" in line and "cannot be drawn" in line for line in logged)
    summary = rrd_summary(tmp_path / "r" / "run.rrd")
    assert "/hull/hull " in summary and "/vol/metrics/volume_l " in summary and "/odd " in summary
    assert "/odd/metrics" not in summary
    assert read_run(tmp_path / "r" / "run.mcap").output("odd", "metrics").scalars == {"v": 1.0}


def test_rebuilding_without_an_artifact_type_skips_its_outputs_only(toy_run, tmp_path, monkeypatch):
    from kinehull.artifacts import ARTIFACT_TYPES

    _, out, _ = toy_run
    monkeypatch.delitem(ARTIFACT_TYPES, "VoxelHull")  # as if defined in a module this process lacks
    problems = mcap_to_rrd(out / "run.mcap", tmp_path / "r.rrd")
    assert problems and all("VoxelHull" in p for p in problems)
    summary = rrd_summary(tmp_path / "r.rrd")
    assert "/hull/hull " not in summary and "/hull " in summary and "/source/sequence/cameras/00 " in summary


def test_older_recordings_with_one_record_per_frame_still_decode(toy_run):
    import numpy as np

    _, _, result = toy_run
    seq = result.output("source", "sequence")
    old = [r for r in seq.to_records() if r[0].get("part") != "view"]
    for k in range(len(seq)):
        v = seq.frame(k)
        arrays = {f"image_{c}": v.images[c] for c in range(len(seq.rig))}
        arrays |= {f"mask_{c}": np.packbits(v.masks[c], axis=None) for c in range(len(seq.rig))}
        old.append(({"part": "frame", "index": k}, arrays))
    assert type(seq).from_records(old).same_as(seq)


def test_keyboard_interrupt_closes_the_recording(registry, toy_pipeline_file, tmp_path, monkeypatch):
    import toy_plugins

    def interrupted(self, ctx, hull):
        raise KeyboardInterrupt

    monkeypatch.setattr(toy_plugins.Volume, "run", interrupted)
    pipeline, _ = load_pipeline(toy_pipeline_file, registry)
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(pipeline, tmp_path / "int", registry, log=lambda s: None)
    rec = read_run(tmp_path / "int" / "run.mcap")
    assert rec.status == "interrupted" and not rec.truncated
    assert rec.nodes["volume"]["status"] == "interrupted"
    assert "/hull/hull " in rrd_summary(tmp_path / "int" / "run.rrd")


def test_composite_stage_records_each_iteration(registry, tmp_path):
    from toy_plugins import em_pipeline

    from kinehull.pipeline import build_pipeline

    raw = em_pipeline({"plugin": "toy-volume", "scale": 2}, iterations=4)
    run_pipeline(build_pipeline(raw, registry), tmp_path / "em", registry, log=lambda s: None)
    rec = read_run(tmp_path / "em" / "run.mcap")
    its = rec.iterations("em", "metrics")
    assert len(its) == 4 and all(m.scalars == its[0].scalars for m in its)
    assert "timelines=['iteration'" in rrd_summary(tmp_path / "em" / "run.rrd")
    assert its[0].scalars["volume_l"] == pytest.approx(2 * rec.output("hull", "hull").volume * 1000)


def test_process_executor_gives_the_same_outputs(registry, toy_pipeline_file, tmp_path):
    from kinehull.executor import ProcessExecutor

    pipeline, _ = load_pipeline(toy_pipeline_file, registry, ["source.frames=3"])
    ex = ProcessExecutor(2)
    try:
        a = run_pipeline(pipeline, tmp_path / "p", registry, ex, log=lambda s: None)
    finally:
        ex.close()
    b = run_pipeline(pipeline, tmp_path / "s", registry, log=lambda s: None)
    assert a.output("source", "sequence").same_as(b.output("source", "sequence"))


def test_entry_point_plugin_from_outside_the_package(tmp_path, monkeypatch):
    """A third-party package registers through the same ``kinehull.plugins`` entry point."""
    import importlib

    pkg = tmp_path / "site"
    (pkg / "thirdparty_hull.py").parent.mkdir()
    (pkg / "thirdparty_hull.py").write_text(
        "from kinehull.hookspec import hookimpl\n"
        "from kinehull_plugins.hull.plugin import VoxelCarving\n"
        "class HalfCarving(VoxelCarving):\n"
        "    '''Third-party variant.'''\n"
        "    name = 'third-party'\n"
        "@hookimpl\n"
        "def kinehull_register_stages(register):\n"
        "    register(HalfCarving)\n"
    )
    dist = pkg / "thirdparty_hull-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: thirdparty-hull\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[kinehull.plugins]\nthird = thirdparty_hull\n")
    monkeypatch.syspath_prepend(str(pkg))
    importlib.invalidate_caches()
    from kinehull.registry import load_registry

    reg = load_registry()
    assert reg.get("hull", "third-party").__module__ == "thirdparty_hull"
    assert reg.get("hull", "voxel-carving")  # built-ins still there, through the same door
    assert reg.distributions().get("thirdparty-hull") == "1.0"
    pipe = tmp_path / "p.toml"
    pipe.write_text(
        '[nodes.s]\nkind = "source"\nplugin = "easymocap"\nparams = { path = "x" }\n'
        '[nodes.h]\nkind = "hull"\nplugin = "third-party"\ninputs = { sequence = "s.sequence" }\n'
    )
    p, _ = load_pipeline(pipe, reg)
    assert p.nodes["h"].stage.__name__ == "HalfCarving"


def test_cli_run_review_replay(tmp_path, capsys):
    """The CLI end to end on a capture written to disk in the EasyMocap layout."""
    from toy_plugins import SphereFrames, sphere_rig

    from kinehull.cli import main
    from kinehull.io.easymocap import write_calibration, write_view

    rig = sphere_rig(4)
    data = tmp_path / "capture"
    write_calibration(data, list(rig.cameras))
    for k in range(2):
        views = SphereFrames(rig)(k)
        for cam, img, mask in zip(rig.cameras, views.images, views.masks):
            write_view(data, cam.name, f"{k:06d}", img, mask)
    pipe = Path(__file__).resolve().parents[1] / "pipelines" / "visual_hull.toml"
    assert (
        main(["run", str(pipe), "--data", str(data), "--out", str(tmp_path / "r"), "--set", "hull.resolution=20"]) == 0
    )
    assert main(["review", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "source/easymocap" in out and "2 frames x 4 cameras (80x60)" in out and "resolution=20" in out
    assert (
        main(
            [
                "replay",
                str(tmp_path / "r"),
                "--from",
                "hull",
                "--out",
                str(tmp_path / "r2"),
                "--set",
                "hull.resolution=10",
            ]
        )
        == 0
    )
    assert main(["view", str(tmp_path / "r2"), "--print-only", "--web"]) == 0
    out = capsys.readouterr().out
    assert "--serve-web --bind 127.0.0.1" in out
    assert main(["review", str(tmp_path / "nothing")]) == 2


def test_capture_with_a_frame_missing_in_one_camera(registry, tmp_path):
    """A frame lacking in one camera is an error naming camera and frame, or skipped on request."""
    from toy_plugins import SphereFrames, sphere_rig

    from kinehull.io.easymocap import write_calibration, write_view
    from kinehull.pipeline import build_pipeline

    rig = sphere_rig(3)
    write_calibration(tmp_path / "cap", list(rig.cameras))
    for k in range(3):
        views = SphereFrames(rig)(k)
        for c, cam in enumerate(rig.cameras):
            if (k, c) != (1, 2):
                write_view(tmp_path / "cap", cam.name, f"{k:06d}", views.images[c], views.masks[c])
    raw = {"nodes": {"src": {"kind": "source", "plugin": "easymocap", "params": {"path": str(tmp_path / "cap")}}}}
    with pytest.raises(RunError, match=r"camera '02' lacks image or mask for frame\(s\) 000001"):
        run_pipeline(build_pipeline(raw, registry), tmp_path / "r1", registry, log=lambda s: None)
    raw["nodes"]["src"]["params"]["skip_incomplete"] = True
    result = run_pipeline(build_pipeline(raw, registry), tmp_path / "r2", registry, log=lambda s: None)
    assert result.output("src", "sequence").frame_names == ["000000", "000002"]
    assert "skipped 1 frame(s)" in review_text(tmp_path / "r2")


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_every_compression_reads_back_the_same_records(registry, toy_run, tmp_path, compression):
    pipeline, out, _ = toy_run
    run_pipeline(pipeline, tmp_path / compression, registry, log=lambda s: None, compression=compression)
    a, b = read_run(out / "run.mcap"), read_run(tmp_path / compression / "run.mcap")
    for topic in a.channels:
        assert a.payloads(topic) == b.payloads(topic), topic
    size_lz4 = (out / "run.mcap").stat().st_size
    size = (tmp_path / compression / "run.mcap").stat().st_size
    assert (size < size_lz4) if compression == "zstd" else (size > size_lz4)


def test_a_folder_that_is_not_a_run_is_not_overwritten(registry, toy_pipeline_file, tmp_path):
    from kinehull.rundir import RunDirError

    mine = tmp_path / "project"
    (mine / "artifacts").mkdir(parents=True)
    (mine / "artifacts" / "thesis.tex").write_text("precious")
    pipeline, _ = load_pipeline(toy_pipeline_file, registry)
    with pytest.raises(RunDirError, match="not a kinehull run directory"):
        run_pipeline(pipeline, mine, registry, log=lambda s: None)
    assert (mine / "artifacts" / "thesis.tex").read_text() == "precious"
    run_pipeline(pipeline, tmp_path / "run", registry, log=lambda s: None)
    run_pipeline(pipeline, tmp_path / "run", registry, log=lambda s: None)  # an earlier run is replaced


def test_replay_reruns_an_overridden_upstream_node(registry, toy_run, tmp_path):
    _, out, _ = toy_run
    result, warnings = replay(out, "hull", tmp_path / "r", registry, ["source.frames=1"])
    assert "re-running it and its dependents too" in warnings[0]
    assert len(result.output("source", "sequence")) == 1
    assert read_run(tmp_path / "r" / "run.mcap").nodes["source"]["status"] == "ok"


def test_empty_optional_output_into_a_required_input_names_both_ends(registry, tmp_path):
    from toy_plugins import SphereFrames, sphere_rig

    from kinehull.io.easymocap import write_calibration, write_view
    from kinehull.pipeline import build_pipeline

    rig = sphere_rig(2)
    write_calibration(tmp_path / "cap", list(rig.cameras))
    views = SphereFrames(rig)(0)
    for c, cam in enumerate(rig.cameras):
        write_view(tmp_path / "cap", cam.name, "000000", views.images[c], views.masks[c])
    raw = {
        "nodes": {
            "src": {"kind": "source", "plugin": "easymocap", "params": {"path": str(tmp_path / "cap")}},
            "eval": {"kind": "evaluator", "plugin": "toy-needs-truth", "inputs": {"truth": "src.ground_truth"}},
        }
    }
    with pytest.raises(RunError, match=r"node 'eval'.*input 'truth' is required, but src.ground_truth .* is empty"):
        run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    assert read_run(tmp_path / "run" / "run.mcap").nodes["eval"]["status"] == "failed"


def test_a_recording_failure_names_node_and_output(registry, toy_pipeline_file, tmp_path):
    from kinehull.recording.writer import RecordingError

    pipeline, _ = load_pipeline(toy_pipeline_file, registry, ["volume.plugin=toy-bad-metrics"])
    with pytest.raises(RecordingError, match="recording output 'metrics' of node 'volume' failed: TypeError"):
        run_pipeline(pipeline, tmp_path / "run", registry, log=lambda s: None)
    rec = read_run(tmp_path / "run" / "run.mcap")
    assert rec.status == "failed" and rec.nodes["hull"]["status"] == "ok"
