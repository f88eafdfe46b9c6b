"""Stage kinds declared by plugins, and plugins that fail to load left out on their own."""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import metadata

import pytest
import toy_plugins

from kinehull.hookspec import ENTRY_POINT_GROUP
from kinehull.pipeline import PipelineError, build_pipeline
from kinehull.registry import load_registry


@dataclass(frozen=True)
class FakeDist:
    name: str
    version: str = "1.0"


@dataclass(frozen=True)
class FakeEntryPoint:
    """What the registry uses of an ``importlib.metadata.EntryPoint``; loads ``value`` for real."""

    name: str
    value: str
    dist: FakeDist
    group: str = ENTRY_POINT_GROUP

    def load(self) -> object:
        return metadata.EntryPoint(self.name, self.value, self.group).load()


@pytest.fixture
def entry_points(monkeypatch):
    """``install(*eps)``: the installed entry points plus fake ones, as the registry sees them."""
    real = metadata.entry_points

    def install(*eps: FakeEntryPoint) -> None:
        monkeypatch.setattr(metadata, "entry_points", lambda **kw: [*real(**kw), *eps])

    return install


def loaded(*extra: object) -> tuple[object, list[str]]:
    warnings: list[str] = []
    return load_registry(extra, warn=warnings.append), warnings


SMOOTHER_PIPELINE = {
    "nodes": {
        "src": {"kind": "source", "plugin": "toy-spheres"},
        "hull": {"kind": "hull", "plugin": "voxel-carving", "inputs": {"sequence": "src.sequence"}},
        "vol": {"kind": "evaluator", "plugin": "toy-volume", "inputs": {"hull": "hull.hull"}},
        "smooth": {"kind": "toy-smoother", "plugin": "toy-smooth", "inputs": {"metrics": "vol.metrics"}},
    }
}


def test_builtin_kinds_come_through_the_same_hook_as_a_plugins_own_kind():
    from kinehull_plugins.kinds import KINDS

    reg, warnings = loaded(toy_plugins, toy_plugins.KindPlugin)
    assert not warnings
    kinds = reg.kinds()
    assert list(kinds)[: len(KINDS)] == list(KINDS)  # built-ins first, in their order
    assert kinds["hull"].plugin.entry_point == "builtin = kinehull_plugins"
    assert kinds["toy-smoother"].description.startswith("smooths metrics")
    assert kinds["toy-smoother"].plugin.name == "KindPlugin"
    assert reg.get("toy-smoother", "toy-smooth") is toy_plugins.Smooth
    assert [s.kind for s in reg.stages()][-1] == "toy-smoother"  # listed in kind order
    p = build_pipeline(SMOOTHER_PIPELINE, reg)
    assert p.nodes["smooth"].stage is toy_plugins.Smooth


def test_a_kind_nobody_declares_is_unknown():
    reg, _ = loaded(toy_plugins)
    with pytest.raises(PipelineError, match=r"node 'smooth': unknown stage kind 'toy-smoother' \(known: source, csp"):
        build_pipeline(SMOOTHER_PIPELINE, reg)


def test_a_kind_declared_twice_alike_is_fine_but_differently_is_an_error_naming_both_plugins():
    reg, warnings = loaded(toy_plugins.KindPlugin, toy_plugins.SameKindPlugin)
    assert not warnings and "toy-smoother" in reg.kinds()
    reg, warnings = loaded(toy_plugins.KindPlugin, toy_plugins.ConflictingKindPlugin)
    assert len(warnings) == 1
    assert "'KindPlugin'" in warnings[0] and "'ConflictingKindPlugin'" in warnings[0]
    assert "smooths metrics" in warnings[0] and "something else entirely" in warnings[0]
    assert reg.kinds()["toy-smoother"].plugin.name == "KindPlugin"  # the first one stands
    assert [b.plugin.name for b in reg.broken] == ["ConflictingKindPlugin"]


BROKEN = {
    "import": ("no_such_module_for_kinehull_tests", r"ModuleNotFoundError: No module named 'no_such_module"),
    "hook": ("toy_plugins:RaisingPlugin", r"kinehull_register_stages raised RuntimeError: the plugin's own bug"),
    "invalid": ("toy_plugins:InvalidPlugin", r"RegistryError: NoKind: unknown stage kind 'no-such-kind'"),
    "unknown hook": ("toy_plugins:UnknownHookPlugin", r"unknown hook 'kinehull_register_frobnicators'"),
}


@pytest.mark.parametrize("case", BROKEN)
def test_a_broken_plugin_is_reported_once_and_left_out_alone(entry_points, case):
    value, error = BROKEN[case]
    entry_points(FakeEntryPoint("bad", value, FakeDist("bad-dist", "0.3")))
    reg, warnings = loaded(toy_plugins, toy_plugins.KindPlugin)
    assert len(warnings) == 1, warnings
    assert "\n" not in warnings[0]
    assert "bad-dist 0.3" in warnings[0] and f"'bad = {value}'" in warnings[0]
    assert re.search(error, warnings[0]), warnings[0]
    (failure,) = reg.broken
    assert failure.plugin.dist == "bad-dist" and "bad" not in reg.plugins
    # everything else loaded as if it were not installed
    assert reg.get("hull", "voxel-carving") and reg.get("toy-smoother", "toy-smooth")
    assert "bad-dist" not in reg.distributions() and "kinehull" in reg.distributions()
    build_pipeline(SMOOTHER_PIPELINE, reg)


def test_a_variant_of_a_broken_plugin_says_the_plugin_failed_to_load(entry_points):
    entry_points(FakeEntryPoint("bad", "toy_plugins:RaisingPlugin", FakeDist("bad-dist")))
    reg, _ = loaded(toy_plugins)
    nodes = {**SMOOTHER_PIPELINE["nodes"]}
    del nodes["smooth"]
    raw = {"nodes": {**nodes, "vol": {**nodes["vol"], "plugin": "toy-orphan"}}}
    with pytest.raises(PipelineError) as err:
        build_pipeline(raw, reg)
    text = str(err.value)
    assert "evaluator plugin 'toy-orphan' is not available: plugin bad-dist 1.0" in text
    assert "failed to load: kinehull_register_stages raised RuntimeError: the plugin's own bug" in text
    assert "unknown" not in text
    assert reg.broken[0].stages == ("evaluator/toy-orphan",)


def test_a_variant_that_a_plugin_failing_to_import_may_have_provided_names_it(entry_points):
    entry_points(FakeEntryPoint("bad", "no_such_module_for_kinehull_tests", FakeDist("bad-dist")))
    reg, _ = loaded(toy_plugins)
    with pytest.raises(PipelineError, match=r"may come from a plugin that failed to load: plugin bad-dist 1.0 .*"):
        build_pipeline(SMOOTHER_PIPELINE, reg)


def test_a_kind_of_a_broken_plugin_says_the_plugin_failed_to_load():
    reg, warnings = loaded(toy_plugins, toy_plugins.BadKindPlugin)
    assert "RegistryError: stage kind 'bad/kind'" in warnings[0] and "toy-smoother" not in reg.kinds()
    with pytest.raises(PipelineError, match=r"plugin 'toy-smooth' is not available: plugin 'BadKindPlugin'"):
        build_pipeline(SMOOTHER_PIPELINE, reg)


def test_a_plugin_left_out_for_its_kinds_may_have_provided_a_variant():
    reg, _ = loaded(toy_plugins, toy_plugins.ConflictingKindPlugin, toy_plugins.KindPlugin)
    with pytest.raises(PipelineError) as err:
        build_pipeline(SMOOTHER_PIPELINE, reg)
    assert "unknown toy-smoother plugin 'toy-smooth' (known toy-smoother plugins: none)" in str(err.value)
    assert "may come from a plugin that failed to load: plugin 'KindPlugin' (passed to load_registry)" in str(err.value)


def test_two_entry_points_of_one_name_keep_the_first(entry_points):
    entry_points(FakeEntryPoint("builtin", "toy_plugins:KindPlugin", FakeDist("other-dist")))
    reg, warnings = loaded()
    assert len(warnings) == 1 and "already loaded" in warnings[0] and "other-dist" in warnings[0]
    assert reg.get("hull", "voxel-carving")


def test_cli_works_beside_a_broken_plugin_and_lists_it_last(entry_points, capsys):
    from kinehull.cli import main

    entry_points(
        FakeEntryPoint("bad", "no_such_module_for_kinehull_tests", FakeDist("bad-dist")),
        FakeEntryPoint("cmds", "toy_plugins:BadCommandsPlugin", FakeDist("cmd-dist")),
    )
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out, err = capsys.readouterr()
    assert "studio" in out  # the built-in plugin's own command is there
    lines = err.splitlines()
    assert len(lines) == 2 and all(line.startswith("kinehull: warning: plugin ") for line in lines), err
    assert "bad-dist 1.0 (entry point 'bad = no_such_module_for_kinehull_tests') failed to load" in lines[0]
    assert "kinehull_add_commands raised ValueError: no commands today" in lines[1]

    assert main(["plugins"]) == 0
    out, err = capsys.readouterr()
    assert len(err.splitlines()) == 2
    head, _, tail = out.partition("plugins that failed to load (left out):")
    assert "hull: builds voxel visual hulls" in head and "  hull/voxel-carving" in head
    assert "initializer: initial segmentation" in head  # a kind without variants is listed too
    assert "bad-dist 1.0" in tail and "ModuleNotFoundError" in tail and "cmd-dist" in tail
