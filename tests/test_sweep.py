"""`kinehull sweep`: one complete run per combination, study.csv/json, plots, resume, shared upstream."""

import csv
import json

import pytest

import kinehull.review as review_mod
import kinehull.sweep as sweep_mod
from kinehull.cli import main
from kinehull.pipeline import PipelineError
from kinehull.review import ReviewError, open_run
from kinehull.sweep import Study, combinations, parse_grid


def study(path, registry, pipeline, grid, log=None):
    lines = [] if log is None else log
    return Study(pipeline, parse_grid(grid), path, registry, log=lines.append), lines


GRID = ["hull.resolution=12,16", "volume.scale=1,2,3"]


def test_every_combination_is_a_complete_run_with_a_row_and_plots(tmp_path, registry, toy_pipeline_file):
    s, log = study(tmp_path / "st", registry, toy_pipeline_file, GRID)
    rows = s.run()
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows)
    with open(tmp_path / "st" / "study.csv") as f:
        table = list(csv.DictReader(f))
    assert [(r["hull.resolution"], r["volume.scale"]) for r in table] == [
        (str(a), str(b)) for a in (12, 16) for b in (1, 2, 3)
    ]
    assert "volume.volume_l" in table[0]  # one column per metric, named node.metric
    by = {(r["hull.resolution"], r["volume.scale"]): float(r["volume.volume_l"]) for r in table}
    assert by[("16", "3")] == pytest.approx(3 * by[("16", "1")])
    doc = json.loads((tmp_path / "st" / "study.json").read_text())
    assert doc["complete"] and doc["grid"] == {"hull.resolution": [12, 16], "volume.scale": [1, 2, 3]}
    plots = sorted(p.name for p in (tmp_path / "st" / "plots").glob("*.png"))
    assert "volume.volume_l__vs__hull.resolution.png" in plots and "volume.volume_l__vs__volume.scale.png" in plots
    for combo in s.combos:
        rec = open_run(tmp_path / "st" / "runs" / combo.name)
        assert rec.status == "ok"


def test_upstream_shared_by_combinations_runs_once(tmp_path, registry, toy_pipeline_file):
    s, log = study(tmp_path / "st", registry, toy_pipeline_file, ["volume.scale=1,2,3"])
    s.run()
    statuses = [open_run(tmp_path / "st" / "runs" / c.name).nodes["hull"]["status"] for c in s.combos]
    assert statuses == ["ok", "replayed", "replayed"]  # the hull was computed once
    assert sum("replayed from" in line for line in log) == 2


def test_a_seed_axis_runs_every_node_of_every_combination(tmp_path, registry, toy_pipeline_file):
    s, _ = study(tmp_path / "st", registry, toy_pipeline_file, ["pipeline.seed=1,2"])
    assert all(r["status"] == "ok" for r in s.run())
    runs = [open_run(tmp_path / "st" / "runs" / c.name) for c in s.combos]
    assert [r.nodes["hull"]["status"] for r in runs] == ["ok", "ok"]  # a seed reaches every node: nothing replayed


def test_killed_halfway_then_resumed_redoes_nothing_complete(tmp_path, registry, toy_pipeline_file, monkeypatch):
    real = sweep_mod.run_pipeline
    calls = []

    def dies_on_the_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    # every run goes through run_pipeline: directly, or through replay when it reuses the source
    monkeypatch.setattr(sweep_mod, "run_pipeline", dies_on_the_third)
    monkeypatch.setattr(review_mod, "run_pipeline", dies_on_the_third)
    grid = ["hull.resolution=10,12,14,16"]
    s, _ = study(tmp_path / "st", registry, toy_pipeline_file, grid)
    with pytest.raises(KeyboardInterrupt):
        s.run()
    with open(tmp_path / "st" / "study.csv") as f:
        assert len(list(csv.DictReader(f))) == 2  # what finished is in the table already
    monkeypatch.setattr(sweep_mod, "run_pipeline", real)
    monkeypatch.setattr(review_mod, "run_pipeline", real)
    s2, log = study(tmp_path / "st", registry, toy_pipeline_file, grid)
    done_before = {c.name: (tmp_path / "st" / "runs" / c.name / "run.mcap").stat().st_mtime_ns for c in s2.combos[:2]}
    rows = s2.run()
    assert len(rows) == 4 and "2 of 4 runs already complete" in log[0]
    for name, mtime in done_before.items():
        assert (tmp_path / "st" / "runs" / name / "run.mcap").stat().st_mtime_ns == mtime


def test_another_grid_in_the_same_folder_is_refused(tmp_path, registry, toy_pipeline_file):
    study(tmp_path / "st", registry, toy_pipeline_file, ["volume.scale=1,2"])[0].run()
    with pytest.raises(ReviewError, match="holds another study"):
        study(tmp_path / "st", registry, toy_pipeline_file, ["volume.scale=1,5"])


@pytest.mark.parametrize(
    "items, message",
    [
        ([], "at least one --grid"),
        (["scale=1,2"], "expected node.param"),
        (["volume.scale="], "expected node.param"),
        (["volume.scale=1,1"], "repeated"),
        (["volume.scale=1", "volume.scale=2"], "swept twice"),
    ],
)
def test_bad_grids(items, message):
    with pytest.raises(PipelineError, match=message):
        parse_grid(items)


def test_names_are_stable_and_typed():
    axes = parse_grid(["align.plugin=temporal-sfs-lm,silhouette-lm", "source.noise.image_sigma=0,0.5"])
    assert axes[1].values == (0, 0.5)
    names = [c.name for c in combinations(axes)]
    assert names[0] == "000_temporal-sfs-lm_0" and names[3] == "003_silhouette-lm_0.5"
    assert combinations(axes)[3].overrides() == ['align.plugin="silhouette-lm"', "source.noise.image_sigma=0.5"]


def test_cli(tmp_path, toy_pipeline_file, capsys):
    # the CLI's registry has no toy plugins: a shipped pipeline, tiny
    code = main(
        ["sweep", "visual_hull", "--grid", "hull.resolution=12,16", "--set", "source.frames=1",
         "--set", "source.width=64", "--set", "source.height=48", "--out", str(tmp_path / "st")]
    )  # fmt: skip
    assert code == 0
    assert "study written to" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "st" / "runs").iterdir() if p.is_dir()) == ["000_12", "001_16"]
