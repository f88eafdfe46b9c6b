"""Bad pipeline files fail before anything runs, with one message naming the problem."""

import copy
import subprocess
import sys
from pathlib import Path

import pytest
from toy_plugins import em_pipeline

from kinehull.cli import main
from kinehull.pipeline import PipelineError, apply_overrides, build_pipeline, load_pipeline, parse_value
from kinehull.registry import load_registry

GOOD = """
[nodes.source]
kind = "source"
plugin = "easymocap"
params = { path = "{data}" }

[nodes.hull]
kind = "hull"
plugin = "voxel-carving"
inputs = { sequence = "source.sequence" }
params = { resolution = 32 }
"""

CASES = {
    "unknown plugin": (
        GOOD.replace('"voxel-carving"', '"voxel-carvng"'),
        ["unknown hull plugin 'voxel-carvng'", "known hull plugins: ", "voxel-carving"],
    ),
    "unknown parameter": (
        GOOD.replace("resolution = 32", "resolutoin = 32"),
        ["node 'hull'", "parameter 'resolutoin': unknown parameter"],
    ),
    "wrong type": (
        GOOD.replace("resolution = 32", 'resolution = "high"'),
        ["node 'hull'", "parameter 'resolution'", "integer", "'high'"],
    ),
    "out of range": (
        GOOD.replace("resolution = 32", "resolution = 1"),
        ["node 'hull'", "parameter 'resolution'", "greater than or equal to 4"],
    ),
    "missing input": (
        GOOD.replace('inputs = { sequence = "source.sequence" }', ""),
        ["node 'hull' (hull/voxel-carving)", "input 'sequence' (MultiViewSequence) is not connected"],
    ),
    "unknown output port": (
        GOOD.replace('"source.sequence"', '"source.frames"'),
        ["has no output 'frames'", "outputs: sequence, ground_truth"],
    ),
    "mistyped port": (
        GOOD.replace('"source.sequence"', '"source.ground_truth"'),
        ["input 'sequence' expects MultiViewSequence", "'source.ground_truth' gives GroundTruth"],
    ),
    "unknown node": (
        GOOD.replace('"source.sequence"', '"camera.sequence"'),
        ["'camera.sequence' does not name 'node.port' of an existing node"],
    ),
    "loop of mismatched ports": (
        GOOD
        + """
[nodes.hull2]
kind = "hull"
plugin = "voxel-carving"
inputs = { sequence = "src2.sequence" }

[nodes.src2]
kind = "hull"
plugin = "voxel-carving"
inputs = { sequence = "hull2.hull" }
""",
        ["input 'sequence' expects MultiViewSequence"],
    ),
    "bad toml": ("[nodes.source\nkind=", ["not valid TOML"]),
    "unknown kind": (GOOD.replace('kind = "hull"', 'kind = "hul"'), ["unknown stage kind 'hul'"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_pipeline_exits_nonzero_naming_the_problem(case, tmp_path, capsys, monkeypatch):
    text, needles = CASES[case]
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("{data}", str(tmp_path / "nowhere")))
    ran = []
    monkeypatch.setattr("kinehull.cli.run_pipeline", lambda *a, **k: ran.append(1))
    code = main(["run", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert not ran and not (tmp_path / "out").exists()
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"


def test_cycle_names_the_nodes(registry):
    # A cycle needs ports of matching types both ways: composite -> hull -> composite.
    raw = {
        "nodes": {
            "p": {"kind": "segmentation", "plugin": "toy-repeat", "inputs": {"hull": "q.hull"}},
            "q": {"kind": "hull", "plugin": "toy-hull-from-metrics", "inputs": {"metrics": "p.metrics"}},
        }
    }
    with pytest.raises(PipelineError, match=r"cycle: (p -> q -> p|q -> p -> q)"):
        build_pipeline(raw, registry)


def test_slot_plugin_is_validated(registry):
    raw = {
        "nodes": {
            "src": {"kind": "source", "plugin": "toy-spheres"},
            "hull": {"kind": "hull", "plugin": "voxel-carving", "inputs": {"sequence": "src.sequence"}},
            "em": {
                "kind": "segmentation",
                "plugin": "toy-repeat",
                "inputs": {"hull": "hull.hull"},
                "params": {"step": {"plugin": "toy-nothing"}},
            },
        }
    }
    with pytest.raises(PipelineError, match="slot 'step'.*unknown evaluator plugin 'toy-nothing'"):
        build_pipeline(raw, registry)
    raw["nodes"]["em"]["params"]["step"] = {"plugin": "toy-volume", "scale": "big"}
    with pytest.raises(PipelineError, match="slot 'step'.*parameter 'scale'"):
        build_pipeline(raw, registry)
    raw["nodes"]["em"]["params"]["step"] = {"plugin": "toy-volume", "scale": 2}
    p = build_pipeline(raw, registry)
    assert p.nodes["em"].params.step.params == {"scale": 2.0}


def test_a_slot_parameter_alone_refines_the_default_slot(registry):
    """``--set em.step.scale=2`` on a node whose file never names its slot keeps the default sub-stage."""
    raw = {
        "nodes": {
            "src": {"kind": "source", "plugin": "toy-spheres"},
            "hull": {"kind": "hull", "plugin": "voxel-carving", "inputs": {"sequence": "src.sequence"}},
            "em": {"kind": "segmentation", "plugin": "toy-repeat", "inputs": {"hull": "hull.hull"}},
        }
    }
    apply_overrides(raw, ["em.step.scale=2"])
    step = build_pipeline(raw, registry).nodes["em"].params.step
    assert step.plugin == "toy-volume" and step.params == {"scale": 2.0}
    apply_overrides(raw, ["em.step.scale=big"])
    with pytest.raises(PipelineError, match="slot 'step'.*parameter 'scale'"):
        build_pipeline(raw, registry)


def test_a_nested_slot_parameter_keeps_the_builders_other_defaults():
    """The body-model builder's EM refiner differs from the refiner's own defaults: setting one of
    its parameters keeps the others, and naming another segmentation plugin drops them."""
    path, registry = Path(__file__).parents[1] / "pipelines" / "body_model.toml", load_registry()
    p, _ = load_pipeline(path, registry, ["model.segmentation.refiner.spatial_window=5"])
    refiner = p.nodes["model"].params.segmentation.params["refiner"]
    assert (refiner["spatial_window"], refiner["spatial_agree"], refiner["min_relative_deg"]) == (5, 4, 20.0)
    p, _ = load_pipeline(path, registry, ["model.segmentation.plugin=studio-truth"])
    assert p.nodes["model"].params.segmentation.plugin == "studio-truth"
    assert "refiner" not in p.nodes["model"].params.segmentation.params


def test_a_slots_variant_change_follows_the_nodes_rule(registry):
    """One rule for ``node.plugin=`` and ``node.slot.plugin=``: the parameters set for the old
    variant (the file's, and the slot's defaults) that the new one takes are kept, the others
    dropped with a warning naming them. Before, a slot's new plugin replaced its defaults silently."""
    path = Path(__file__).parents[1] / "pipelines" / "body_model.toml"
    p, warnings = load_pipeline(path, registry, ["model.segmentation.plugin=studio-truth"])
    assert p.nodes["model"].params.segmentation.plugin == "studio-truth"
    assert warnings == [
        "node 'model' slot 'segmentation': variant changed from 'em' to 'studio-truth', which does not take the "
        "parameter(s) refiner (the slot's default): dropped (set them again with --set)"
    ]
    # the file's articulated-lm -> the builder's default robust-svd: the slot default's rank_tol for
    # EM's motions comes back (robust-svd's own default is 0.05)
    p, warnings = load_pipeline(path, registry, ["model.joints.plugin=robust-svd"])
    joints = p.nodes["model"].params.joints
    assert (joints.plugin, joints.params["rank_tol"], warnings) == ("robust-svd", 0.15, [])
    # robust-svd -> svd in the refinement's start slot (nested): that rank_tol is kept
    p, warnings = load_pipeline(path, registry, ["model.joints.start.plugin=svd"])
    start = p.nodes["model"].params.joints.params["start"]
    assert (start["plugin"], start["rank_tol"], warnings) == ("svd", 0.15, [])
    # naming the variant it already has changes nothing, nested too
    p, warnings = load_pipeline(path, registry, ["model.segmentation.refiner.plugin=scr-tcr"])
    refiner = p.nodes["model"].params.segmentation.params["refiner"]
    assert (refiner["spatial_window"], refiner["spatial_agree"], warnings) == (3, 4, [])

    raw = em_pipeline({"plugin": "toy-volume", "scale": 2.0})  # the file's slot parameter
    warnings = apply_overrides(raw, ["em.step.plugin=toy-fail"], registry.parameter_names, registry.slot_defaults)
    assert raw["nodes"]["em"]["params"]["step"] == {"plugin": "toy-fail"}
    assert warnings == [
        "node 'em' slot 'step': variant changed from 'toy-volume' to 'toy-fail', which does not take the "
        "parameter(s) scale: dropped (set them again with --set)"
    ]
    assert build_pipeline(raw, registry).nodes["em"].params.step.plugin == "toy-fail"
    raw = em_pipeline({"plugin": "toy-volume"})  # an override set before the change goes the same way
    warnings = apply_overrides(
        raw, ["em.step.scale=3", "em.step.plugin=toy-fail"], registry.parameter_names, registry.slot_defaults
    )
    assert "scale" in warnings[0] and raw["nodes"]["em"]["params"]["step"] == {"plugin": "toy-fail"}


def test_overrides(registry, toy_pipeline_file):
    p, warnings = load_pipeline(toy_pipeline_file, registry, ["hull.resolution=12", "source.frames=1"])
    assert p.nodes["hull"].params.resolution == 12 and p.nodes["source"].params.frames == 1
    assert not warnings
    p, warnings = load_pipeline(toy_pipeline_file, registry, ["hull.plugin=voxel-carving"])
    assert p.nodes["hull"].params.resolution == 24 and not warnings
    p, warnings = load_pipeline(toy_pipeline_file, registry, ["volume.scale=2", "volume.plugin=toy-fail"])
    assert p.nodes["volume"].stage.name == "toy-fail"
    assert warnings == [
        "node 'volume': variant changed to 'toy-fail', which does not take the file parameter(s) scale: "
        "dropped (set them again with --set)"
    ]
    with pytest.raises(PipelineError, match="no node 'hul'"):
        load_pipeline(toy_pipeline_file, registry, ["hul.resolution=3"])
    with pytest.raises(PipelineError, match="expected node.param=value"):
        load_pipeline(toy_pipeline_file, registry, ["resolution"])
    raw = {"nodes": {"a": {"kind": "hull", "plugin": "x", "params": {"r": 1}}}}
    warnings = apply_overrides(raw, ["a.plugin=y", "a.inputs.sequence=s.sequence", "a.slot.alpha=0.5"])
    assert raw["nodes"]["a"] == {
        "kind": "hull",
        "plugin": "y",
        "params": {"slot": {"alpha": 0.5}},
        "inputs": {"sequence": "s.sequence"},
    }
    assert "dropped" in warnings[0]
    assert parse_value("96") == 96 and parse_value("true") is True and parse_value("abc") == "abc"
    assert parse_value("[1, 2]") == [1, 2]


def test_resolved_pipeline_round_trips(registry, toy_pipeline_file, tmp_path):
    p, _ = load_pipeline(toy_pipeline_file, registry, ["hull.bounds=[[-1,-1,0],[1,1,2]]"])
    again = tmp_path / "resolved.toml"
    again.write_text(p.to_toml())
    q, _ = load_pipeline(again, registry)
    assert q.to_toml() == p.to_toml()
    assert q.nodes["hull"].params == p.nodes["hull"].params


def test_console_script_output_piped_into_head_ends_quietly():
    exe = Path(sys.executable).parent / "kinehull"
    proc = subprocess.Popen([str(exe), "plugins"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()
    proc.stdout.close()  # as `| head -1` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0 and "Traceback" not in err and "BrokenPipe" not in err


def test_console_script_reports_errors_without_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace('"voxel-carving"', '"nope"').replace("{data}", "x"))
    exe = Path(sys.executable).parent / "kinehull"
    proc = subprocess.run([str(exe), "run", str(path), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "unknown hull plugin 'nope'" in proc.stderr


def test_swapping_to_a_variant_with_other_ports_says_what_to_rewire(registry):
    raw = {
        "nodes": {
            "src": {"kind": "source", "plugin": "toy-spheres"},
            "hull": {"kind": "hull", "plugin": "voxel-carving", "inputs": {"sequence": "src.sequence"}},
        }
    }
    wired = copy.deepcopy(raw)
    apply_overrides(wired, ["hull.plugin=refined-voxel"])
    with pytest.raises(
        PipelineError, match=r"'motions' \(RigidMotions\) is not connected: wire it with --set hull\.inputs\.motions="
    ):
        build_pipeline(wired, registry)
    wired["nodes"]["hull"]["inputs"]["motions"] = "src.sequence"
    apply_overrides(wired, ["hull.plugin=voxel-carving"])
    with pytest.raises(
        PipelineError, match=r"no input port 'motions'.*drop the wire with --set hull\.inputs\.motions="
    ):
        build_pipeline(wired, registry)
    apply_overrides(wired, ["hull.inputs.motions="])
    assert "motions" not in wired["nodes"]["hull"]["inputs"]
    build_pipeline(wired, registry)  # valid again


def test_the_seed_is_set_like_a_parameter(registry, toy_pipeline_file):
    p, _ = load_pipeline(toy_pipeline_file, registry, ["pipeline.seed=7"])
    assert p.info.seed == 7
    with pytest.raises(PipelineError, match="the pipeline table has name, description, seed"):
        load_pipeline(toy_pipeline_file, registry, ["pipeline.sead=7"])
