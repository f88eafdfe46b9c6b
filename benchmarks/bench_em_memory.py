"""Peak memory of the joint pipeline's EM (``pipelines/joint.toml``), against the code before the EM
shared its frames (``ANCHOR_REV``), measured in the same run.

Each run is a fresh process, so that its peak is its own: the runner's per-node peak resident set
(VmHWM, reset before every node) of the ``em`` node, its wall and CPU time, the largest node peak,
the process's CPU time, and the joint figures (which must not change). The row's time is the EM's
CPU time (wall time on the shared machine is noise). The anchor runs the same pipeline on
the sources of ``ANCHOR_REV`` (``git archive`` into a temporary folder, put first on PYTHONPATH).

    .venv/bin/python benchmarks/bench_em_memory.py                  # 320x240, 20 frames, new and anchor
    .venv/bin/python benchmarks/bench_em_memory.py --quick          # bench_joint's quick setting
    .venv/bin/python benchmarks/bench_em_memory.py --no-anchor --set source.width=640 --set source.height=480
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: The last commit before the EM shared its frames (and before FrameImages stopped holding itself).
ANCHOR_REV = "d57248c"
FULL = ["source.frames=20"]


def child(overrides: list[str]) -> dict:
    """One joint pipeline run in this process: the EM's peak, wall and CPU time, the figures."""
    sys.path.insert(0, str(HERE))
    import bench_joint

    from kinehull.pipeline import load_pipeline
    from kinehull.registry import load_registry
    from kinehull.runner import run_pipeline

    cpu: dict[str, float] = {}  # CPU time at each node's start and end (the runner logs both)

    def log(line: str) -> None:
        if line.startswith("node 'em'") and line.endswith("running"):
            cpu["start"] = time.process_time()
        elif "start" in cpu and "end" not in cpu and line.lstrip().startswith("done in"):
            cpu["end"] = time.process_time()

    t0 = time.process_time()
    registry = load_registry()
    pipeline, _ = load_pipeline(bench_joint.PIPELINE, registry, overrides)
    result = run_pipeline(pipeline, Path(tempfile.mkdtemp()) / "run", registry, log=log)
    em = result.nodes["em"]
    return {
        "em_peak_mb": round(em.peak_mb),
        "em_s": round(em.wall_s, 1),
        "em_cpu_s": round(cpu["end"] - cpu["start"], 1),
        "max_node_peak_mb": round(max(n.peak_mb for n in result.nodes.values())),
        "cpu_s": round(time.process_time() - t0, 1),
        "figures": bench_joint.figures(result),
    }


def measure(overrides: list[str], sources: Path | None = None) -> dict:
    """``child`` in a fresh process, on ``sources`` (an old tree: framework/, plugins/) when given."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    if sources is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(sources / "framework"), str(sources / "plugins")])
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", *(f"--set={o}" for o in overrides)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def anchor_sources(rev: str, into: Path) -> Path:
    """The framework and plugins of ``rev`` extracted under ``into``."""
    data = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "framework", "plugins"], capture_output=True, check=True
    ).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    return into


def row(size: str, new: dict, old: dict | None, rev: str) -> dict:
    note = f"EM peak {new['em_peak_mb']} MB"
    if old is not None:
        note += f" vs {old['em_peak_mb']} MB ({old['em_peak_mb'] / new['em_peak_mb']:.2f}x less)"
        note += "; figures equal" if new["figures"] == old["figures"] else "; FIGURES DIFFER"
    return {
        "stage": "joint pipeline: em node, CPU",
        "size": size,
        "time_s": new["em_cpu_s"],
        "anchor": f"em before the shared frames ({rev})" if old else "",
        "anchor_time_s": old["em_cpu_s"] if old else None,
        "ratio": old["em_cpu_s"] / new["em_cpu_s"] if old else None,
        "peak_mb": new["em_peak_mb"],
        "anchor_peak_mb": old["em_peak_mb"] if old else None,
        "memory_ratio": old["em_peak_mb"] / new["em_peak_mb"] if old else None,
        "note": note,
        "new": new,
        "old": old,
    }


def rows(quick: bool, overrides: list[str] | None = None, anchor: bool = True, rev: str = ANCHOR_REV) -> list[dict]:
    sys.path.insert(0, str(HERE))
    import bench_joint

    settings = [*(bench_joint.QUICK if quick else FULL), *(overrides or [])]
    new = measure(settings)
    old = None
    if anchor:
        with tempfile.TemporaryDirectory() as tmp:
            old = measure(settings, anchor_sources(rev, Path(tmp)))
    return [row(" ".join(settings), new, old, rev)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="pipeline override, repeatable")
    ap.add_argument("--no-anchor", action="store_true", help="this checkout only")
    ap.add_argument("--rev", default=ANCHOR_REV, help="the anchor's git revision")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.overrides)), flush=True)
        return
    for r in rows(args.quick, args.overrides, not args.no_anchor, args.rev):
        print(f"{r['stage']}  [{r['size']}]")
        print(f"  new:    {r['new']}")
        if r["old"] is not None:
            print(f"  anchor: {r['old']}")
            print(f"  EM peak memory ratio (anchor / new): {r['memory_ratio']:.2f}; CPU time ratio {r['ratio']:.2f}")


if __name__ == "__main__":
    main()
