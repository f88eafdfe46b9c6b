"""Composite stages: sub-stages run through ``ctx.run_stage`` are checked like nodes, and each
recorded iteration reaches run.mcap and the rerun writer while the stage goes on."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import toy_plugins

from kinehull.artifacts import Metrics
from kinehull.pipeline import build_pipeline
from kinehull.recording.mcap_index import McapFile
from kinehull.recording.mcap_store import read_run
from kinehull.recording.rrd_convert import McapToRerun
from kinehull.runner import RunError, run_pipeline
from kinehull.stage import Context

VIOLATIONS = {  # after "sub-stage evaluator/toy-misbehave: "
    "list": r"run\(\) returned list, expected a dict of outputs",
    "port": r"run\(\) returned outputs \['metric'\], the stage declares \['metrics'\]",
    "type": r"output 'metrics' is VoxelHull, declared Metrics",
    "none": r"output 'metrics' is None but is not optional",
}


@pytest.mark.parametrize("how", VIOLATIONS)
def test_a_sub_stage_breaking_its_output_contract_fails_the_node_naming_sub_stage_and_port(registry, tmp_path, how):
    pipeline = build_pipeline(toy_plugins.em_pipeline({"plugin": "toy-misbehave", "how": how}), registry)
    prefix = r"node 'em' \(segmentation/toy-repeat\) failed: TypeError: sub-stage evaluator/toy-misbehave: "
    with pytest.raises(RunError, match=prefix + VIOLATIONS[how]):
        run_pipeline(pipeline, tmp_path / "r", registry, log=lambda s: None)
    assert read_run(tmp_path / "r" / "run.mcap").nodes["em"]["status"] == "failed"


def test_run_stage_checks_the_inputs_it_is_given(tmp_path):
    def unused(*args: object) -> None:
        raise AssertionError("not called")

    ctx = Context("em", tmp_path, unused, lambda *a: None, unused, unused)
    step = toy_plugins.Volume(toy_plugins.VolumeParams())
    with pytest.raises(TypeError, match=r"sub-stage evaluator/toy-volume: no input port 'hul' \(inputs: hull\)"):
        ctx.run_stage(step, hul=None)
    with pytest.raises(TypeError, match=r"sub-stage evaluator/toy-volume: input 'hull' is required"):
        ctx.run_stage(step)
    with pytest.raises(TypeError, match=r"iteration 2: output 'metrics' is dict, not an Artifact"):
        ctx.record_iteration(2, {"metrics": {"volume": 1.0}})  # type: ignore[dict-item]


class Drawn:
    """Stands in for the writer process's RerunRecorder: what was logged, in order."""

    def __init__(self) -> None:
        self.log: list[tuple[str, str, int | None]] = []

    def write_artifact(self, node: str, port: str, artifact: object, iteration: int | None = None) -> None:
        self.log.append((node, port, iteration))

    def write_text(self, entity: str, markdown: str) -> None:
        self.log.append((entity, "card", None))


def test_each_iteration_is_recorded_and_drawn_while_the_next_one_runs(registry, tmp_path, monkeypatch):
    from kinehull.recording import rrd_process

    told: list[int] = []  # the byte offsets the writer process was told to log up to
    advance = rrd_process.RrdWriter.advance

    def noting(self, end, modules):  # type: ignore[no-untyped-def]
        advance(self, end, modules)
        told.append(end)

    monkeypatch.setattr(rrd_process.RrdWriter, "advance", noting)
    waited: list[bool] = []
    volume = toy_plugins.Volume.run

    def waits_for_the_last_iteration(self, ctx, hull):  # type: ignore[no-untyped-def]
        # Iteration k starts only once the writer process was told about iteration k-1 (after
        # the src and hull nodes): with advances only after nodes, this would never happen.
        deadline = time.monotonic() + 20
        while len(told) < 2 + len(waited) and time.monotonic() < deadline:
            time.sleep(0.005)
        waited.append(len(told) >= 2 + len(waited))
        return volume(self, ctx, hull)

    monkeypatch.setattr(toy_plugins.Volume, "run", waits_for_the_last_iteration)
    pipeline = build_pipeline(toy_plugins.em_pipeline({"plugin": "toy-volume", "scale": 2}), registry)
    result = run_pipeline(pipeline, tmp_path / "em", registry, log=lambda s: None)
    assert waited == [True, True, True]
    assert len(told) == 6  # src, hull, iterations 0..2, em

    mcap = tmp_path / "em" / "run.mcap"
    rec = read_run(mcap)
    its = rec.iterations("em", "metrics")
    volume_l = 2 * rec.output("hull", "hull").volume * 1000
    assert [m.scalars["volume_l"] for m in its] == pytest.approx([volume_l] * 3)
    assert isinstance(result.output("em", "metrics"), Metrics)

    # What the writer process logs at each advance it was told: iteration k before the node ends.
    drawn = Drawn()
    convert = McapToRerun(McapFile(mcap), drawn)  # type: ignore[arg-type]
    for k, end in enumerate(told[2:5]):
        convert.advance(end)
        assert drawn.log[-1] == ("em", "metrics", k) and ("em", "card", None) not in drawn.log
    convert.advance(told[5])
    assert drawn.log[-2:] == [("em", "metrics", None), ("em", "card", None)]


def test_iterations_of_a_recording_without_iteration_marks_are_drawn_with_their_node(registry, tmp_path, monkeypatch):
    """Older recordings have no marks: their iterations are drawn when the node's record comes."""
    from kinehull.recording.mcap_store import McapRecorder

    monkeypatch.setattr(McapRecorder, "write_iteration", lambda self, node, k: self._file.tell())
    pipeline = build_pipeline(toy_plugins.em_pipeline({"plugin": "toy-volume"}, iterations=2), registry)
    run_pipeline(pipeline, tmp_path / "em", registry, log=lambda s: None)
    drawn = Drawn()
    McapToRerun(McapFile(Path(tmp_path / "em" / "run.mcap")), drawn).advance()  # type: ignore[arg-type]
    em = [entry for entry in drawn.log if entry[0] == "em"]
    assert set(em[:-1]) == {("em", "metrics", 0), ("em", "metrics", 1), ("em", "metrics", None)}
    assert em[-1] == ("em", "card", None)


def test_warnings_inside_a_scope_name_the_item(tmp_path):
    """A composite running one sub-stage per item (the body-model builder: per exercise) names the
    item in every warning given inside, nested scopes outermost first; outside, none."""
    ctx = Context("model", tmp_path, None, lambda *a: None, None, None)  # type: ignore[arg-type]
    with ctx.scope("exercise 'left_elbow'"):
        ctx.warn("EM did not converge")
        with ctx.scope("frame 3"):
            ctx.warn("few points")
    ctx.warn("done")
    assert ctx.warnings == [
        "exercise 'left_elbow': EM did not converge",
        "exercise 'left_elbow': frame 3: few points",
        "done",
    ]


def test_held_warnings_are_collected_with_their_own_scopes_and_shown_if_the_block_fails(tmp_path):
    """A composite re-running a sub-stage holds the warnings about results it will replace, and
    gives again those it keeps, in its own scopes; a failure inside shows what was held."""
    ctx = Context("em", tmp_path, None, lambda *a: None, None, None)  # type: ignore[arg-type]
    with ctx.scope("exercise 'left_elbow'"):
        with ctx.held_warnings() as held:
            with ctx.scope("part 'arm'"):
                ctx.warn("alignment probably failed")
        assert ctx.warnings == [] and held == ["part 'arm': alignment probably failed"]
        ctx.warn(f"iteration 3: {held[0]}")
        with pytest.raises(ValueError), ctx.held_warnings():
            ctx.warn("few points")
            raise ValueError("no part left")
    assert ctx.warnings == [
        "exercise 'left_elbow': iteration 3: part 'arm': alignment probably failed",
        "exercise 'left_elbow': few points",
    ]


def test_an_iterating_sub_stage_run_again_is_numbered_on_not_merged(registry, tmp_path):
    """A composite that runs its loop once per item (the body model: the EM per exercise) records
    each item's iterations 0, 1 again: they are numbered on after the last, every one readable
    (before, the second item's iteration 0 was merged with the first's and could not be decoded)."""
    raw = toy_plugins.em_pipeline({"plugin": "toy-volume"}, iterations=2)
    raw["nodes"]["em"]["params"]["repeats"] = 3
    run_pipeline(build_pipeline(raw, registry), tmp_path / "em", registry, log=lambda s: None)
    its = read_run(tmp_path / "em" / "run.mcap").iterations("em", "metrics")
    assert len(its) == 6 and all(isinstance(m, Metrics) for m in its)


def test_iteration_numbers_per_port():
    """Each port numbers its own series: one starting again moves on past the last; a port seen first
    keeps the stage's numbers; a series that goes on keeps its shift."""
    recorded: list[tuple[int, tuple[str, ...]]] = []
    ctx = Context("model", Path("."), None, lambda *a: None, lambda n, k, out: recorded.append((k, tuple(out))), None)  # type: ignore[arg-type]
    m = Metrics({"scalars": {}})
    for item in range(2):
        for k in range(3):
            ctx.record_iteration(k, {"segmentation": m, "changes": m})
        ctx.record_iteration(item, {"joints": m, "none": None})
    assert [k for k, _ in recorded] == [0, 1, 2, 0, 3, 4, 5, 1]


def test_a_slot_with_params_set_keeps_its_own_others():
    from kinehull.stage import Slot

    slot = Slot(plugin="temporal-sfs-lm", reference=3, alpha=50)
    moved = slot.with_params(reference=0, keep_share=0.01)
    assert moved.plugin == "temporal-sfs-lm" and moved.params == {"reference": 0, "alpha": 50, "keep_share": 0.01}
    assert slot.params == {"reference": 3, "alpha": 50}  # a new slot: the composite's parameters stay as given
