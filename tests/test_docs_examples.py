"""The documentation cannot drift from the code: every block of README.md and docs/*.md is executed
or checked against what the code does (how: tests/docs_runner.py and docs/contributing.md).

- shell and untagged blocks: every ``kinehull`` command runs, in page order, in the page's own
  folder, at small settings (``docs_runner.SMALL``); a benchmark line's options are checked against
  its ``--help``; the README's test command is compared with what ``.ci/run`` runs;
- python blocks run, in page order, in one namespace per page (``<!-- example: given NAME -->``
  hands a block the inputs it names, ``GIVENS``);
- toml blocks: a whole pipeline runs; a ``[nodes.*]`` fragment is merged into the first shipped
  pipeline it fits and the nodes it needs run; the plugin entry-point table is the group the
  registry reads;
- json and text blocks that show a file or an output are compared with a real one (``CHECKS``);
  the mermaid diagram names registered kinds and variants and real artifact types; any other block
  carries ``<!-- example: illustrative: REASON -->``;
- the tutorial's step blocks are run by tests/test_tutorial.py;
- every command also parses with the real parser and loads its pipeline (cheap, and it still
  checks the blocks that skip for want of ``../shared``); every relative link and anchor resolves.
"""

from __future__ import annotations

import ast
import inspect
import json
import re
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import docs_runner as dr
import numpy as np
import pytest

from kinehull.cli import build_parser
from kinehull.pipeline import PIPELINES, load_pipeline, pipeline_path, validate_params
from kinehull.registry import load_registry

ROOT = dr.ROOT
ALL = dr.ALL


def by_lang(*langs: str) -> list[dr.Block]:
    return [b for b in ALL if b.lang in langs]


@pytest.fixture(scope="module")
def registry():
    return load_registry()


# --- page sessions ------------------------------------------------------------------------------


@dataclass
class Outcome:
    notes: list[str] = field(default_factory=list)
    skipped: str = ""
    error: BaseException | None = None


OUTCOMES: dict[dr.Block, Outcome] = {}


def outcome(block: dr.Block) -> Outcome:
    """Run ``block`` once, after the blocks above it on its page (each also once)."""
    if block in OUTCOMES:
        return OUTCOMES[block]
    page_blocks = [b for b in ALL if b.page == block.page]
    for earlier in page_blocks[: page_blocks.index(block)]:
        outcome(earlier)
    session = dr.SESSIONS[block.page]
    result = Outcome()
    try:
        with session.inside():
            result.notes = execute(block, session)
    except dr.NeedsShared as exc:
        result.skipped = str(exc)
    except (Exception, SystemExit) as exc:  # reported by the block's own test (and by a later block that needs it)
        result.error = exc
    OUTCOMES[block] = result
    return result


@pytest.mark.parametrize("block", ALL, ids=str)
def test_block(block, docs_pages):
    result = outcome(block)
    for note in result.notes:
        print(note)
    if result.error is not None:
        raise result.error
    if result.skipped:
        pytest.skip(result.skipped)


def execute(block: dr.Block, session: dr.Session) -> list[str]:
    """Run or check one block; notes of what was checked rather than run."""
    marker = block.marker
    if marker == "tutorial step":  # small as written: tests/test_tutorial.py checks where they end
        return [
            n for line in dr.command_lines(block.text) for n in dr.run_line(session, line, str(block), ci_line, False)
        ]
    if marker.startswith("illustrative:"):
        assert marker.partition(":")[2].strip(), f"{block}: say why the block is illustrative"
        assert not any(dr.is_command(line) for line in dr.command_lines(block.text)), (
            f"{block}: an illustrative block holds a command: run it instead"
        )
        return [f"{block}: illustrative ({marker.partition(':')[2].strip()})"]
    if marker.startswith("not run:"):
        assert marker.partition(":")[2].strip(), f"{block}: say why the block is not run"
        return [f"{block}: not run ({marker.partition(':')[2].strip()})"]
    assert not marker or marker.startswith("given "), f"{block}: unknown marker {marker!r} (docs/contributing.md)"
    for name, (matches, check) in CHECKS.items():
        if matches(block):
            return [f"{block}: compared with {name}", *(check(block, session) or [])]
    if block.lang == "python":
        return python_block(block, session)
    if block.lang == "toml":
        return toml_block(block, session)
    if block.lang == "mermaid":
        return mermaid_block(block)
    lines = [line for line in dr.command_lines(block.text) if dr.is_command(line)]
    assert lines, (
        f"{block}: a {block.lang} block that is neither a command, a checked sample nor marked "
        "<!-- example: illustrative: REASON --> (docs/contributing.md)"
    )
    other = [line for line in dr.command_lines(block.text) if not dr.is_command(line)]
    assert not other, f"{block}: lines the runner cannot run: {other}"
    notes, skipped = [], []
    for line in lines:
        try:
            notes += dr.run_line(session, line, str(block), ci_line)
        except dr.NeedsShared as exc:  # the rest of the block still runs
            skipped.append(str(exc))
    if skipped:
        raise dr.NeedsShared("; ".join(skipped))
    return notes


def ci_line() -> str:
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line.startswith("python3 ")]
    assert len(ci) == 1, ".ci/run holds one command line"
    return ci[0]


# --- python -------------------------------------------------------------------------------------


def given_aligner_inputs(session: dr.Session) -> dict[str, Any]:
    """A 3-frame turntable of the analytic scene at 80x60: what docs/aligner.md's API block takes."""
    from kinehull_plugins.studio import analytic

    scene = analytic.person_scene()
    cameras = analytic.person_cameras(8, 80, 60)
    true_poses = analytic.turntable_poses(3, step_deg=8.0)
    renders = [scene.render(cameras, M) for M in true_poses]
    points = [scene.visible_points(cameras, M, n=150, seed=k) for k, M in enumerate(true_poses)]
    return {
        "cameras": cameras,
        "images": np.stack([r.images for r in renders]),
        "masks": np.stack([r.masks for r in renders]),
        "positions": [p[0] for p in points],
        "colors": [p[1] for p in points],
        "visible": [p[2] for p in points],
        "true_poses": true_poses,
        "inside": scene.inside,
    }


def given_joint_motions(session: dr.Session) -> dict[str, Any]:
    """Two parts' motions (F, 4, 4) about a known joint centre ``c``: docs/joints.md's fit."""
    from kinehull.geometry import rigid

    c = np.array([0.1, 0.2, 1.3])
    M_A = np.stack([rigid.from_params(np.array([0.0, 0.0, 0.05 * t, 0.01 * t, 0.0, 0.0])) for t in range(6)])
    about_c = []
    for t in range(6):  # the child turns about c (in the parent's frame) by a growing angle
        R = rigid.from_params(np.array([0.3 * np.sin(t), 0.2 * t, 0.0, 0.0, 0.0, 0.0]))[:3, :3]
        about_c.append(np.block([[R, (c - R @ c)[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
    M_B = np.stack([A @ B for A, B in zip(M_A, about_c, strict=True)])
    return {"M_A": M_A, "M_B": M_B, "c": c, "true_centre": c}


#: ``<!-- example: given NAME -->``: the names a python block is handed (built at small size).
GIVENS: dict[str, Callable[[dr.Session], dict[str, Any]]] = {
    "aligner inputs": given_aligner_inputs,
    "joint motions": given_joint_motions,
}


def python_block(block: dr.Block, session: dr.Session) -> list[str]:
    notes = []
    if block.marker.startswith("given "):
        name = block.marker[len("given ") :]
        assert name in GIVENS, f"{block}: no given {name!r} in tests/test_docs_examples.py GIVENS"
        session.namespace.update(GIVENS[name](session))
        notes.append(f"{block}: run with the given {name!r}")
    for path in dr.needed(block.text, set()):
        if not (session.folder / path).exists():
            dr.kinehull(session, dr.NEEDS[path], f"{block} (making its input {path})")
    exec(compile(block.text, str(block), "exec"), session.namespace)
    return notes


# --- toml ---------------------------------------------------------------------------------------


def toml_block(block: dr.Block, session: dr.Session) -> list[str]:
    data = tomllib.loads(block.text)
    registry = load_registry()
    if "project" in data:
        groups = data["project"].get("entry-points", {})
        from kinehull.hookspec import ENTRY_POINT_GROUP

        assert ENTRY_POINT_GROUP in groups, f"{block}: the registry reads entry points {ENTRY_POINT_GROUP!r}"
        return [f"{block}: the entry-point group is the one the registry loads ({ENTRY_POINT_GROUP})"]
    nodes = data.get("nodes", {})
    assert nodes, f"{block}: neither a pipeline, a [nodes.*] fragment nor a pyproject table"
    for name, node in nodes.items():
        stage = registry.get(node["kind"], node["plugin"])
        validate_params(stage, node.get("params", {}), f"{block}: node {name!r}", registry)
    n = block.line
    if "pipeline" in data:
        path = session.folder / f"example_{n}.toml"
        path.write_text(block.text)
        dr.kinehull(session, ["run", path.name, "--out", f"runs/example_{n}"], str(block))
        return [f"{block}: the pipeline ran"]
    host, merged = host_pipeline(block, data, registry)
    path = session.folder / f"example_{n}.toml"
    path.write_text(toml_text(merged))
    for p in dr.needed(block.text, set()):
        if not (session.folder / p).exists():
            dr.kinehull(session, dr.NEEDS[p], f"{block} (making its input {p})")
    dr.kinehull(session, ["run", path.name, "--out", f"runs/example_{n}"], str(block))
    return [
        f"{block}: merged into pipelines/{host}.toml; its nodes and those they read ran ({', '.join(merged['nodes'])})"
    ]


#: Shipped pipelines a fragment may be merged into, the quickest first.
HOSTS = ("visual_hull", "rigid_sfs", "hull_sequence", "silhouettes", "joint", "body_model", "mocap", "dino_hull")


def host_pipeline(block: dr.Block, data: dict, registry) -> tuple[str, dict]:
    """The first shipped pipeline that the fragment fits, cut to the fragment and what it reads."""
    from kinehull.pipeline import read_pipeline_file

    errors = []
    fits = [h for h in HOSTS if set(data["nodes"]) <= set(read_pipeline_file(PIPELINES / f"{h}.toml")["nodes"])]
    for name in [*fits, *(h for h in HOSTS if h not in fits)]:
        path = PIPELINES / f"{name}.toml"
        raw = read_pipeline_file(path)
        raw["nodes"] = {**raw["nodes"], **data["nodes"]}
        raw["nodes"] = ancestors(raw["nodes"], set(data["nodes"]))
        raw["pipeline"]["name"] = path.stem  # its small settings apply
        candidate = ROOT / f".example_{block.line}.toml"
        try:
            candidate.write_text(toml_text(raw))
            load_pipeline(candidate, registry)
            return path.stem, raw
        except Exception as exc:
            errors.append(f"{path.stem}: {exc}")
        finally:
            candidate.unlink(missing_ok=True)
    raise AssertionError(f"{block}: the fragment fits no shipped pipeline:\n" + "\n".join(errors))


def ancestors(nodes: dict[str, dict], wanted: set[str]) -> dict[str, dict]:
    keep, todo = set(), list(wanted)
    while todo:
        name = todo.pop()
        if name in keep or name not in nodes:
            continue
        keep.add(name)
        todo += [ref.split(".")[0] for ref in nodes[name].get("inputs", {}).values() if ref]
    return {k: v for k, v in nodes.items() if k in keep}


def toml_text(raw: dict) -> str:
    from kinehull.pipeline import toml_value

    lines = ["[pipeline]", *(f"{k} = {toml_value(v)}" for k, v in raw.get("pipeline", {}).items())]
    for name, node in raw["nodes"].items():
        lines += ["", f"[nodes.{name}]", *(f"{k} = {toml_value(v)}" for k, v in node.items())]
    return "\n".join(lines) + "\n"


# --- mermaid ------------------------------------------------------------------------------------


def mermaid_block(block: dr.Block) -> list[str]:
    import kinehull.artifacts as artifacts

    registry = load_registry()
    kinds = set(registry.kinds())
    variants = {s.name for s in registry.stages()}
    labels = re.findall(r"\w+\[([\w-]+)", block.text) + re.findall(r"\w+\[\(([\w-]+)\)\]", block.text)
    unknown = [w for w in labels if w not in kinds | variants | {"review"}]
    assert not unknown, f"{block}: the diagram names no registered kind or variant {unknown}"
    types = set(re.findall(r"\|(\w+)\|", block.text))
    missing = [t for t in types if not hasattr(artifacts, t)]
    assert not missing, f"{block}: no artifact type(s) {missing}"
    return [f"{block}: {len(labels)} kinds/variants and {len(types)} artifact types exist"]


# --- blocks compared with a real file or output -------------------------------------------------


def starts(text: str) -> Callable[[dr.Block], bool]:
    return lambda b: b.text.lstrip().startswith(text)


def check_metrics_json(block: dr.Block, session: dr.Session) -> list[str]:
    sample = json.loads(block.text)
    if not (session.folder / "runs/rigid").exists():
        dr.kinehull(session, dr.NEEDS["runs/rigid"], str(block))
    real = json.loads((session.folder / "runs/rigid/artifacts/metrics.json").read_text())
    assert sample["format"] == real["format"]
    for node, ports in sample["nodes"].items():
        for port, m in ports.items():
            have = real["nodes"][node][port]
            for part in ("scalars", "arrays"):
                assert set(m[part]) <= set(have[part]), (
                    f"{block}: {node}.{port} has no {set(m[part]) - set(have[part])}"
                )
    return []


def check_poses_json(block: dr.Block, session: dr.Session) -> list[str]:
    real = json.loads((session.folder / "runs/mocap/artifacts/poses.json").read_text())
    named = set(re.findall(r'"([\w.]+)":', block.text))
    assert set(real) == {k for k in named if k in real} and set(real) <= named, (
        f"{block}: poses.json holds {sorted(real)}"
    )
    assert real["format"] == "kinehull-poses" and real["method"] == "hierarchical"
    for group in ("joints", "dof", "limb_error"):
        shown = {k for k in named if k in real[group]}
        assert shown, f"{block}: none of the {group} it names is in poses.json ({sorted(real[group])[:4]}...)"
    assert {"left_shoulder"} <= set(real["joints"]) and {"root.rx", "left_elbow.flex"} <= set(real["dof"])
    assert {"torso", "left_shoulder"} <= set(real["limb_error"])
    return []


def check_model_json(block: dr.Block, session: dr.Session) -> list[str]:
    real = json.loads((session.folder / "runs/model/artifacts/model.json").read_text())
    named = set(re.findall(r'"(\w+)"', block.text))
    assert set(real) <= named, f"{block}: model.json also has {set(real) - named}"
    assert set(real["tree"]) <= named and set(real["tree"]["joints"][0]) <= named
    assert real["format"] == "kinehull-body-model" and real["format_version"] == 1
    assert real["light"] in ("lambert", "none")  # a studio acquisition records its light (docs/tracking.md)
    assert len(real["dof_names"]) == 22 and len(real["joint_residuals_mm"]) == 8 and len(real["part_points"]) == 9
    with np.load(session.folder / "runs/model/artifacts/model.npz", allow_pickle=False) as npz:
        assert set(npz.files) == {"points", "colors"} and len(npz["points"]) == sum(real["part_points"])
        assert npz["points"].dtype == np.float64 and npz["colors"].dtype == np.float32
    return []


def check_acquisition_layout(block: dr.Block, session: dr.Session) -> list[str]:
    named = set(re.findall(r"DIR/(\w+)/", block.text)) | set(re.findall(r"\b((?:left|right)_\w+)\b", block.text))
    real = {p.name for p in (session.folder / "data/acq").iterdir() if p.is_dir()}
    assert named == real, f"{block}: the folder the studio writes holds {sorted(real)}"
    return []


def check_capture_layout(block: dr.Block, session: dr.Session) -> list[str]:
    capture = session.folder / "runs/turntable"
    for line in block.text.splitlines():
        pattern = line.split()[0].rstrip(",").replace("<out>/", "")
        for part in [pattern, *re.findall(r"(\w+\.yml)", line)]:
            glob = re.sub(r"<\w+>", "*", part)
            assert list(capture.glob(glob)), f"{block}: a studio capture has no {part}"
    return []


def check_signatures(block: dr.Block, session: dr.Session) -> list[str]:
    import kinehull_plugins.csp as csp
    from kinehull_plugins.sources import middlebury

    text = " ".join(block.text.split())
    checked = 0
    for name, params in re.findall(r"(\w+)\((.*?)\)\s*->", text):
        fn = getattr(csp, name, None) or getattr(middlebury, name)
        sig = inspect.signature(fn)
        for item in [p.strip() for p in params.split(",") if p.strip()]:
            pname, _, default = item.partition("=")
            assert pname in sig.parameters, f"{block}: {name} has no parameter {pname!r}"
            if default:
                real = sig.parameters[pname].default
                assert real == ast.literal_eval(default), f"{block}: {name}({pname}=...) defaults to {real!r}"
        documented = {p.strip().partition("=")[0] for p in params.split(",")}
        assert set(sig.parameters) <= documented, f"{block}: {name} also takes {set(sig.parameters) - documented}"
        checked += 1
    assert checked >= 8
    return [f"{checked} signatures"]


def check_calib_usage(block: dr.Block, session: dr.Session) -> list[str]:
    parser = build_parser(load_registry())
    args = parser.parse_args(
        ["calib", "convert", "IN", "OUT", "--to", "colmap", "--from", "easymocap", "--binary", "--force"]
    )
    assert args.input == Path("IN") and args.output == Path("OUT") and args.binary and args.force
    usage = dr.call_main(["calib", "convert", "--help"]).out
    flags = set(re.findall(r"--\w+", block.text))
    assert flags <= set(re.findall(r"--\w+", usage)), f"{block}: the usage line names {flags}"
    return []


def check_set_forms(block: dr.Block, session: dr.Session) -> list[str]:
    registry = load_registry()
    checked = 0
    for item in re.findall(r"^--set (\S+)", block.text, flags=re.M):
        node = item.split(".")[0]
        shipped = sorted(PIPELINES.glob("*.toml"))
        hosts = shipped if node == "pipeline" else [p for p in shipped if f"[nodes.{node}]" in p.read_text()]
        errors = []
        for host in hosts:
            try:
                load_pipeline(host, registry, [item])
                break
            except Exception as exc:
                errors.append(f"{host.stem}: {exc}")
        else:
            raise AssertionError(f"{block}: --set {item} loads with no shipped pipeline: {errors}")
        checked += 1
    assert "--data" in block.text
    return [f"{checked} --set forms loaded"]


def check_plugin_warning(block: dr.Block, session: dr.Session) -> list[str]:
    from importlib import metadata

    from test_registry import FakeDist, FakeEntryPoint

    package = session.folder / "plugin_example" / "my_package"
    package.mkdir(parents=True, exist_ok=True)
    (package / "__init__.py").write_text("")
    (package / "hull.py").write_text("import scipy_extra\n")
    sys.path.insert(0, str(package.parent))
    real = metadata.entry_points
    fake = FakeEntryPoint("mine", "my_package.hull", FakeDist("my-package", "1.0"))
    try:
        metadata.entry_points = lambda **kw: [*real(**kw), fake]  # type: ignore[assignment]
        warnings: list[str] = []
        load_registry(warn=warnings.append)
    finally:
        metadata.entry_points = real  # type: ignore[assignment]
        sys.path.remove(str(package.parent))
        sys.modules.pop("my_package", None)
    assert [f"kinehull: warning: {w}" for w in warnings] == [block.text.strip()]
    return []


def check_printed_line(block: dr.Block, session: dr.Session) -> list[str]:
    """An output line: some docs command printed it (numbers aside)."""
    pattern = re.sub(r"\d+", r"\\d+", re.escape(block.text.strip()))
    printed = "\n".join(text for s in dr.SESSIONS.values() for text in s.printed)
    if not re.search(pattern, printed):  # no docs command before it printed it: run one as the console script does
        from kinehull.recording import rrd_process

        rrd_process.finish_in_background()
        try:
            result = dr.call_main(dr.small_command(["run", "visual_hull", "--out", "runs/printed"]))  # not a copy
        finally:
            rrd_process.finish_in_background(False)
        printed = result.out + result.err
    assert re.search(pattern, printed), f"{block}: no command prints this"
    return []


def check_rigid_diagram(block: dr.Block, session: dr.Session) -> list[str]:
    registry = load_registry()
    raw = tomllib.loads((PIPELINES / "rigid_sfs.toml").read_text())["nodes"]
    named = re.findall(r"(\w+) \(([\w| -]+)\)", block.text)
    for node, variants in named:
        assert node in raw, f"{block}: rigid_sfs has no node {node!r}"
        have = {s.name for s in registry.stages() if s.kind == raw[node]["kind"]}
        assert {v.strip() for v in variants.split("|")} <= have, f"{block}: {node} variants {variants} vs {have}"
    for node, file in re.findall(r"(\w+)\s+→ (artifacts/[\w.]+)", block.text):
        assert node in raw and (session.folder / "runs/rigid" / file).is_file(), f"{block}: {node} -> {file}"
    assert len(named) >= 5
    return []


#: Blocks that show a file or an output, compared with the real one: name -> (which block, check).
CHECKS: dict[str, tuple[Callable[[dr.Block], bool], Callable[[dr.Block, dr.Session], list[str] | None]]] = {
    "the metrics.json a rigid_sfs run writes": (starts('{\n "format": "kinehull-metrics/1"'), check_metrics_json),
    "the poses.json the tracking run above writes": (starts('{"format": "kinehull-poses"'), check_poses_json),
    "the model.json/npz the body model run above writes": (starts("model.json  {"), check_model_json),
    "the acquisition folder the studio writes": (starts("DIR/reference/"), check_acquisition_layout),
    "the capture folder the studio command above writes": (starts("<out>/intri.yml"), check_capture_layout),
    "the functions' signatures": (starts("extract_csps(cameras"), check_signatures),
    "the calib convert parser": (starts("kinehull calib convert IN OUT"), check_calib_usage),
    "pipelines loaded with each --set form": (starts("--set hull.resolution=96"), check_set_forms),
    "the registry's warning for a plugin that fails to import": (
        starts("kinehull: warning: plugin"),
        check_plugin_warning,
    ),
    "what a run prints": (starts("run.rrd: being finished"), check_printed_line),
    "the rigid_sfs pipeline's nodes, variants and files": (starts("source (studio | easymocap)"), check_rigid_diagram),
}


# --- static checks of every command, and the links ----------------------------------------------


def commands(block: dr.Block) -> list[tuple[str, list[str]]]:
    """``kinehull`` command lines of a block (continuations joined, comments cut)."""
    out = []
    for line in dr.command_lines(block.text):
        for argv in dr.segments(line):
            k = dr.kinehull_argv(dr.cut_redirect(argv)[0])
            if k is not None:
                out.append((f"{block}: {line}", k))
    return out


def checked_as_sample(block: dr.Block) -> bool:
    return block.marker.startswith("illustrative:") or any(matches(block) for matches, _ in CHECKS.values())


COMMANDS = [
    c
    for b in ALL
    if b.lang not in ("python", "toml", "json", "mermaid") and not checked_as_sample(b)
    for c in commands(b)
]


def test_examples_were_found():
    assert len(COMMANDS) > 40 and len(by_lang("python")) > 8, "the extractor lost its examples"
    assert sum(b.marker == "tutorial step" for b in ALL) >= 7


@pytest.mark.parametrize("where, argv", COMMANDS, ids=[c[0][:90] for c in COMMANDS])
def test_command_examples_parse_and_load(where, argv, registry):
    parser = build_parser(registry)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        pytest.fail(f"{where}: the command line does not parse (exit {exc.code})")
    if argv[0] in ("run", "sweep") and getattr(args, "data", None) in (None, []):
        path = pipeline_path(args.pipeline)
        if path.is_file() and path.is_relative_to(ROOT / "pipelines"):
            overrides = list(args.overrides)
            if argv[0] == "sweep":  # each axis at its first value
                overrides += [
                    f"{key}={values.split(',')[0]}" for key, _, values in (g.partition("=") for g in args.grid)
                ]
            load_pipeline(path, registry, overrides)


def _slug(heading: str) -> str:
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def links() -> list[tuple[str, Path, str]]:
    out = []
    for page in dr.PAGES:
        text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
        for target in LINK.findall(text):
            if re.match(r"^[a-z]+:", target):
                continue  # http:, https:, mailto:
            out.append((f"{page.relative_to(ROOT)} -> {target}", page, target))
    return out


@pytest.mark.parametrize("where, page, target", links(), ids=[w for w, _, _ in links()])
def test_links(where, page, target):
    file, _, anchor = target.partition("#")
    dest = (page.parent / file).resolve() if file else page
    assert dest.exists(), f"{where}: no such file"
    if anchor and dest.suffix == ".md":
        headings = {_slug(m) for m in re.findall(r"^#+\s+(.*)$", dest.read_text(), flags=re.M)}
        assert anchor in headings, f"{where}: no heading #{anchor} in {dest.name}"
