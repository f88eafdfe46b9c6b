"""Executing the documentation: the blocks of README.md and docs/*.md, and the commands they hold.

Every page is a *session*: its blocks run in page order in one folder of their own (``<tmp>/<page>/
checkout``, the working directory, with ``<tmp>/<page>/shared`` linking to the real ``../shared``
when it is present), so a command that reads an earlier block's run finds it, and a Python block
sees the names the page's earlier Python blocks defined.

A command runs as written, with two kinds of additions, both documented here:

- **small settings** (``SMALL``): per shipped pipeline, caps on the sizes (frames, image size, grid
  resolution) appended as ``--set`` (a value the command sets itself is kept when it is no larger,
  else capped); ``studio render`` gets ``--frames/--width/--height`` capped likewise; ``view`` gets
  ``--print-only`` (the viewer is a window). Two are choices rather than sizes, and apply only when
  the command does not choose itself: the body model uses the studio's true segmentation (EM over 8
  exercises is minutes; EM itself runs in the ``joint`` examples), as the demo and the tutorial do.
- **inputs created first** (``NEEDS``): a path a command reads (``my_capture``, ``data/raw``,
  ``RUN``, ...) that no earlier block of its page made is made by the command given here, at small
  settings, before it runs.

Identical commands (the same pipeline, overrides and data, whatever ``--out``) run once per test
session; a later one gets a copy of the first's folder. Commands that read ``../shared`` skip (with
the reason) when it is absent, as on a fresh clone.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import re
import shlex
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARKER = re.compile(r"^<!--\s*(example|tutorial):\s*(.*?)\s*-->$")


@dataclass(frozen=True)
class Block:
    page: Path
    line: int
    lang: str
    text: str
    marker: str  # the text of a ``<!-- example: ... -->`` line right above it, "tutorial step", or ""

    def __str__(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """Fenced blocks (untagged ones as ``text``) and indented code blocks (``indented``)."""
    lines = page.read_text().splitlines()
    out, i = [], 0

    def marker(start: int) -> str:
        m = MARKER.match(lines[start - 1].strip()) if start > 0 else None
        if not m:
            return ""
        return "tutorial step" if m.group(1) == "tutorial" else m.group(2)

    while i < len(lines):
        m = re.match(r"^(\s*)```(\w*)", lines[i])
        if m:
            start, lang, body = i, m.group(2) or "text", []
            i += 1
            while i < len(lines) and not lines[i].strip().startswith("```"):
                body.append(lines[i][len(m.group(1)) :])
                i += 1
            out.append(Block(page, start + 1, lang, "\n".join(body), marker(start)))
        elif lines[i].startswith("    ") and (i == 0 or not lines[i - 1].strip()):
            start, body = i, []
            while i < len(lines) and (lines[i].startswith("    ") or not lines[i].strip()):
                body.append(lines[i][4:])
                i += 1
            out.append(Block(page, start + 1, "indented", "\n".join(body).rstrip(), marker(start - 1)))
            continue
        i += 1
    return out


ALL = [b for p in PAGES for b in blocks(p)]

# --- command lines ------------------------------------------------------------------------------

KINEHULL = (".venv/bin/kinehull", "kinehull")
#: The environment's own setup (the tests run inside that environment: not run again).
SETUP = ("python3 -m venv", ".venv/bin/pip install")


def command_lines(text: str) -> list[str]:
    """The block's command lines: continuations joined, comments and blank lines dropped."""
    joined = re.sub(r"\\\n\s*", " ", text)
    return [line.strip() for line in joined.splitlines() if line.strip() and not line.strip().startswith("#")]


def is_command(line: str) -> bool:
    return line.startswith((*[k + " " for k in KINEHULL], ".venv/bin/", "python3 "))


def segments(line: str) -> list[list[str]]:
    """The ``&&``-separated commands of a line, each as argv (a trailing ``# comment`` cut)."""
    words = shlex.split(line, comments=True)
    out: list[list[str]] = [[]]
    for w in words:
        if w == "&&":
            out.append([])
        else:
            out[-1].append(w)
    return [s for s in out if s]


def kinehull_argv(argv: list[str]) -> list[str] | None:
    return argv[1:] if argv and argv[0] in KINEHULL else None


def cut_redirect(argv: list[str]) -> tuple[list[str], str | None]:
    """``[..., '>', 'file']`` -> the command and the file its output goes to."""
    if ">" in argv:
        i = argv.index(">")
        return argv[:i], argv[i + 1]
    return argv, None


# --- small settings -----------------------------------------------------------------------------

#: Per shipped pipeline: caps on sizes (``key: cap``; the command's value is kept when no larger).
SMALL: dict[str, dict[str, int]] = {
    "visual_hull": {"source.width": 80, "source.height": 60, "hull.resolution": 32},
    "rigid_sfs": {"source.frames": 8, "source.width": 80, "source.height": 60, "hull.resolution": 32},
    "hull_sequence": {"source.frames": 3, "source.width": 80, "source.height": 60, "hulls.resolution": 32},
    "silhouettes": {"source.frames": 3, "source.width": 80, "source.height": 60, "hull.resolution": 32},
    # EM needs ~10 frames of 160x120 to find the elbow's second part; fewer iterations keep it short
    "joint": {"source.frames": 10, "source.width": 160, "source.height": 120, "em.max_iterations": 2},
    "body_model": {"source.frames": 6, "source.width": 80, "source.height": 60},
    "mocap": {"source.frames": 3, "source.width": 80, "source.height": 60},
    "dino_hull": {"hull.resolution": 48},
}
#: Per shipped pipeline: caps for a run on a capture on disk (``--data``; the videos of the Pose2Sim
#: demo are 100 frames of 1088x1920).
DATA_SMALL: dict[str, dict[str, int]] = {"silhouettes": {"source.stop": 3}}
#: Per shipped pipeline: choices made for a short run only when the command does not make them.
SMALL_CHOICES: dict[str, dict[str, str]] = {
    "body_model": {"model.segmentation.plugin": "studio-truth", "model.joints.plugin": "robust-svd"}
}
#: ``studio render`` caps (an exercise clip feeds the joint pipeline: the joint's sizes).
RENDER_CAPS = {"--frames": 8, "--width": 80, "--height": 60}
EXERCISE_CAPS = {"--frames": 10, "--width": 160, "--height": 120}
#: A benchmark named in the docs: caps on its size flags (``flag: cap``).
SCRIPT_CAPS: dict[str, dict[str, int]] = {}


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def small_overrides(pipeline: str, overrides: list[str], data: bool) -> list[str]:
    """The ``--set`` items appended to a ``run``/``sweep``/``demo`` of ``pipeline`` (see ``SMALL``)."""
    given: dict[str, str] = {}
    for item in overrides:
        key, _, value = item.partition("=")
        given[key] = value
    out = []
    caps = {**SMALL.get(pipeline, {}), **(DATA_SMALL.get(pipeline, {}) if data else {})}
    for key, cap in caps.items():
        if data and key.startswith("source.") and key not in DATA_SMALL.get(pipeline, {}):
            continue  # --data replaced the source: the capture on disk has its own (small) size
        value = _number(given[key]) if key in given else None
        if key not in given or (value is not None and value > cap):
            out.append(f"{key}={cap}")
    for key, choice in SMALL_CHOICES.get(pipeline, {}).items():
        if key not in given:
            out.append(f"{key}={choice}")
    return out


def capped_flags(argv: list[str], caps: dict[str, int]) -> list[str]:
    """``argv`` with each capped flag's value lowered to its cap (added when absent)."""
    argv = list(argv)
    for flag, cap in caps.items():
        if flag in argv:
            i = argv.index(flag) + 1
            value = _number(argv[i])
            if value is not None and value > cap:
                argv[i] = str(cap)
        else:
            argv += [flag, str(cap)]
    return argv


# --- inputs a command reads, made first when no earlier block made them --------------------------

RIGID_CAPTURE = ["studio", "render", "--like", "rigid_sfs", "--out"]
#: path -> the kinehull command that makes it (run at small settings, in the page's folder).
NEEDS: dict[str, list[str]] = {
    "data/turntable": [*RIGID_CAPTURE, "data/turntable"],
    "data/my_capture": [*RIGID_CAPTURE, "data/my_capture"],
    "my_capture": [*RIGID_CAPTURE, "my_capture"],
    "path/to/capture": ["studio", "render", "--like", "rigid_sfs", "--frames", "4", "--out", "path/to/capture"],
    "data/acq": ["studio", "render", "--acquisition", "data/acq"],
    "data/raw": ["studio", "render", "--motion", "turntable", "--background", "plate", "--out", "data/raw"],
    "colmap_project": ["calib", "convert", "my_capture", "colmap_project", "--to", "colmap"],
    "metashape_export": ["calib", "convert", "my_capture", "metashape_export", "--to", "metashape"],
    "runs/rigid": ["run", "rigid_sfs", "--out", "runs/rigid"],
    "RUN": ["run", "body_model", "--out", "RUN"],
    "CLIP": [
        "studio",
        "render",
        "--motion",
        "exercise:left_shoulder",
        "--frames",
        "3",
        "--width",
        "80",
        "--height",
        "60",
        "--out",
        "CLIP",
    ],
}


def needed(text: str, outs: set[str]) -> list[str]:
    """The ``NEEDS`` paths that ``text`` reads (not those it writes, ``outs``)."""
    found = []
    for path in NEEDS:
        if path in outs:
            continue
        if re.search(rf"(?<![\w./-]){re.escape(path)}(?![\w.-])", text):
            found.append(path)
    return found


def outputs_of(argv: list[str]) -> set[str]:
    out = set()
    for flag in ("--out", "--acquisition"):
        if flag in argv:
            out.add(argv[argv.index(flag) + 1].rstrip("/"))
    if argv[:2] == ["calib", "convert"] and len(argv) > 3:
        out.add(argv[3].rstrip("/"))
    return out


# --- running kinehull in this process -----------------------------------------------------------


@dataclass
class Result:
    code: int
    out: str
    err: str


def call_main(argv: list[str]) -> Result:
    """``kinehull ARGV`` in this process (the plugins load once), its output captured."""
    from kinehull.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: a bad command line, or --help
            code = exc.code if isinstance(exc.code, int) else 1
    return Result(code, out.getvalue(), err.getvalue())


def wait_for_recordings(folder: Path) -> None:
    """Wait until the rerun writers have finished every ``run.rrd`` under ``folder``."""
    from kinehull.recording import rrd_lock

    for rrd in folder.glob("**/*.rrd"):
        rrd_lock.wait_until_written(rrd)


@dataclass
class Session:
    """One page's folder, its Python namespace, how far it has run, and what it printed."""

    folder: Path
    namespace: dict[str, Any] = field(default_factory=lambda: {"__name__": "__doc_example__"})
    done: int = 0
    printed: list[str] = field(default_factory=list)

    @contextlib.contextmanager
    def inside(self) -> Iterator[None]:
        here = Path.cwd()
        os.chdir(self.folder)
        try:
            yield
        finally:
            os.chdir(here)


#: The page sessions of this test session (``open_sessions``).
SESSIONS: dict[Path, Session] = {}


def open_sessions(root: Path) -> dict[Path, Session]:
    """Each page's folder: ``ROOT/<page>/checkout``, with ``ROOT/<page>/shared`` -> ../shared."""
    for page in PAGES:
        base = root / page.stem
        (base / "checkout").mkdir(parents=True)
        if SHARED.is_dir():
            (base / "shared").symlink_to(SHARED, target_is_directory=True)
        SESSIONS[page] = Session(base / "checkout")
    return SESSIONS


def close_sessions() -> None:
    for session in SESSIONS.values():
        wait_for_recordings(session.folder)
    SESSIONS.clear()
    RUN_CACHE.clear()
    if os.environ.get("KINEHULL_DOCS_TIMES"):  # where the docs' run time goes
        Path(os.environ["KINEHULL_DOCS_TIMES"]).write_text(
            "".join(f"{t:6.2f} s  {where}  kinehull {cmd}\n" for t, where, cmd in sorted(TIMES, reverse=True))
        )


#: (seconds, where, command) of every command run: the slowest are what to shrink.
TIMES: list[tuple[float, str, str]] = []

#: Runs already made this test session: their key -> the folder (a copy serves the same command).
RUN_CACHE: dict[tuple[Any, ...], Path] = {}


def shared_missing(text: str) -> bool:
    return "../shared" in text and not SHARED.is_dir()


class NeedsShared(Exception):
    """The command reads ``../shared``, which this checkout lacks."""


def kinehull(session: Session, argv: list[str], where: str, stdout_to: str | None = None, small: bool = True) -> Result:
    """Run one ``kinehull`` command of a page the way the module docstring says (``small``: with
    the small settings; a tutorial step is small as written)."""
    argv = small_command(argv) if small else argv
    outs = outputs_of(argv)
    for path in needed(" ".join(argv), outs):
        if not (session.folder / path).exists():
            kinehull(session, NEEDS[path], f"{where} (making its input {path})")
    key = cache_key(argv)
    out_dir = session.folder / next(iter(outs)) if key and outs else None
    if key in RUN_CACHE and out_dir is not None:
        wait_for_recordings(RUN_CACHE[key])
        if out_dir.exists():
            shutil.rmtree(out_dir)
        shutil.copytree(RUN_CACHE[key], out_dir, symlinks=True)
        return Result(0, f"(the same command ran before: a copy of {RUN_CACHE[key]})\n", "")
    if argv[:2] == ["calib", "convert"] and out_dir is None:
        target = session.folder / argv[3]
        if target.exists():  # each example writes a fresh OUT, as a reader running it alone has it
            shutil.rmtree(target)
    started = time.perf_counter()
    with demo_settings() if argv[0] == "demo" else contextlib.nullcontext():
        result = call_main(argv)
    TIMES.append((time.perf_counter() - started, where, shlex.join(argv)))
    session.printed += [result.out, result.err]
    assert result.code == 0, (
        f"{where}\nkinehull {shlex.join(argv)}\nexit {result.code}\n{result.out[-3000:]}\n{result.err[-3000:]}"
    )
    if stdout_to:
        (session.folder / stdout_to).write_text(result.out)
    if key and out_dir is not None:
        RUN_CACHE[key] = out_dir
    return result


@contextlib.contextmanager
def demo_settings() -> Iterator[None]:
    """``kinehull demo``'s body model and clip at the small settings of their pipelines."""
    import kinehull.cli as cli

    saved = cli.DEMO_BODY_MODEL_SETTINGS, cli.DEMO_MOCAP_SETTINGS
    cli.DEMO_BODY_MODEL_SETTINGS = (*saved[0], *small_overrides("body_model", list(saved[0]), False))
    cli.DEMO_MOCAP_SETTINGS = (*saved[1], *small_overrides("mocap", list(saved[1]), False))
    try:
        yield
    finally:
        cli.DEMO_BODY_MODEL_SETTINGS, cli.DEMO_MOCAP_SETTINGS = saved


def small_command(argv: list[str]) -> list[str]:
    """``argv`` with the small settings of its command (module docstring)."""
    from kinehull.pipeline import pipeline_path, read_pipeline_file

    command = argv[0]
    if command in ("run", "sweep", "demo"):
        path = pipeline_path("rigid_sfs" if command == "demo" else argv[1])
        raw = read_pipeline_file(path) if path.is_file() else {}
        name = path.stem if path.parent == ROOT / "pipelines" else raw.get("pipeline", {}).get("name", "")
        sets = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--set"]
        data = "--data" in argv
        extra = [
            s
            for s in small_overrides(name, sets, data)
            if data and s.startswith("source.") or takes(raw.get("nodes", {}), sets, s)  # --data: another source
        ]
        return [*argv, *(w for item in extra for w in ("--set", item))]
    if argv[:2] == ["studio", "render"]:
        exercise = any(a.startswith("exercise:") for a in argv)
        return capped_flags(argv, EXERCISE_CAPS if exercise else RENDER_CAPS)
    if command == "view" and "--print-only" not in argv:
        return [*argv, "--print-only"]
    return argv


@functools.cache
def registry() -> Any:
    from kinehull.registry import load_registry

    return load_registry()


def takes(nodes: dict[str, Any], sets: list[str], item: str) -> bool:
    """Whether the pipeline's node (with the command's variant) has the parameter ``item`` sets."""
    node, _, param = item.partition("=")[0].partition(".")
    if node not in nodes or param == "plugin":
        return node in nodes
    plugin = next((s.partition("=")[2] for s in sets if s.startswith(f"{node}.plugin=")), nodes[node]["plugin"])
    stage = registry().get(nodes[node]["kind"], plugin)
    return param.split(".")[0] in stage.Params.model_fields


def cache_key(argv: list[str]) -> tuple[Any, ...] | None:
    """What makes two commands the same run (``--out`` aside); None for one not worth sharing."""
    if argv[0] not in ("run", "sweep") and argv[:2] != ["studio", "render"]:
        return None
    if "--data" in argv and not argv[argv.index("--data") + 1].startswith("../shared/"):
        return None  # reads a folder of the page's own, which may differ between pages
    words, sets = [], {}
    i = 0
    while i < len(argv):
        if argv[i] == "--set":
            key, _, value = argv[i + 1].partition("=")
            sets[key] = value
            i += 2
        elif argv[i] in ("--out", "--acquisition"):
            words.append(argv[i])  # the flag matters (a capture or an acquisition), not the folder
            i += 2
        else:
            words.append(argv[i])
            i += 1
    return (*words, *sorted(sets.items()))


#: Command lines checked, not run, and why (anything else that is not kinehull fails the test).
NOT_RUN: dict[str, str] = {
    ".venv/bin/mkdocs serve": "a server: tests/test_docs_site.py builds the same site with --strict",
}


def run_line(session: Session, line: str, where: str, ci_line: Callable[[], str], small: bool = True) -> list[str]:
    """Run one command line of a block; the notes of what was checked rather than run. A
    benchmark line runs only when not ``small`` (a tutorial step): else its options are checked."""
    notes = []
    if line.startswith(SETUP[0]) and "ruff check" in line:
        assert line == ci_line(), f"{where}: the README's test command is not what .ci/run runs"
        return [f"{line[:40]}...: what CI runs (.ci/run), which runs these tests: compared, not run again"]
    for prefix, why in NOT_RUN.items():
        if line.startswith(prefix):
            return [f"{line}: not run: {why}"]
    for argv in segments(line):
        if argv[:3] == ["python3", "-m", "venv"] or argv[:2] == [".venv/bin/pip", "install"]:
            notes.append(f"{shlex.join(argv)}: the environment these tests run in: not run again")
            continue
        argv, stdout_to = cut_redirect(argv)
        k = kinehull_argv(argv)
        if k is not None:
            if shared_missing(" ".join(k)) or shared_missing(_pipeline_text(k)):
                raise NeedsShared(f"{where}: `{line}` reads ../shared/data, absent here")
            kinehull(session, k, where, stdout_to, small)
        elif argv[0] == ".venv/bin/python" and argv[1].startswith("benchmarks/"):
            notes.append(script(session, argv[1:], where) if small else run_script(session, argv[1:], where))
        else:
            raise AssertionError(f"{where}: `{shlex.join(argv)}`: the docs runner does not know this command")
    return notes


def _pipeline_text(argv: list[str]) -> str:
    """The pipeline a ``run``/``sweep`` reads, as text, with its overrides applied (for ``../shared``)."""
    from kinehull.pipeline import pipeline_path

    if argv[0] not in ("run", "sweep") or "--data" in argv:
        return ""
    path = pipeline_path(argv[1])
    if not path.is_file():
        return ""
    text = path.read_text()
    sets = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--set"]
    if any(s.startswith("source.motion=") and "../shared" not in s for s in sets):
        text = text.replace("../shared", "")  # the shipped clip replaced by a studio motion
    return text


def run_script(session: Session, argv: list[str], where: str) -> str:
    """Run the checkout's script with this interpreter, in the page's folder."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, str(ROOT / argv[0]), *argv[1:]], capture_output=True, text=True, timeout=300)
    session.printed += [done.stdout, done.stderr]
    assert done.returncode == 0, (
        f"{where}: {shlex.join(argv)}\nexit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    )
    return f"{shlex.join(argv)}: ran"


def script(session: Session, argv: list[str], where: str) -> str:
    """A benchmark script line: its usage checked against the script's own ``--help``."""
    import subprocess
    import sys

    path = ROOT / argv[0]
    assert path.is_file(), f"{where}: no script {argv[0]}"
    usage = subprocess.run(
        [sys.executable, str(path), "--help"], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    flags = [w.strip("[]") for w in argv[1:] if w.strip("[]").startswith("--")]
    missing = [f for f in flags if f not in usage]
    assert not missing, f"{where}: {argv[0]} has no option(s) {missing}"
    files = [w for w in argv[1:] if w.endswith((".toml", ".py"))]
    assert all((ROOT / f).is_file() for f in files), f"{where}: {files}: no such file"
    return f"{shlex.join(argv)}: a benchmark (minutes at its settings): its options checked against --help, not run"
