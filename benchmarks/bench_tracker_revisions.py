"""The tracker of another revision against this tree's, on the same frames, in one run.

    .venv/bin/python benchmarks/bench_tracker_revisions.py --base bcde8f1
    .venv/bin/python benchmarks/bench_tracker_revisions.py --base bcde8f1 --no-recovery
    .venv/bin/python benchmarks/bench_tracker_revisions.py --base bcde8f1 --width 640 --frames 20
    .venv/bin/python benchmarks/bench_tracker_revisions.py --quick

``--base``'s ``framework/`` and ``plugins/`` are exported (``git archive``) to a temporary folder
and put first on the ``PYTHONPATH`` of a child process; this tree runs in another child at the
same time, clip by clip (``--repeats`` rounds), so both see the same machine load. Each
child tracks ``bench_tracker``'s capture of the clip (rendered once, by the parent, and shared as
an ``.npz``) with the default options of its own tree, recovery included (``--no-recovery``: off,
to time the fit apart from recovery's attempts), from the true first
pose, and reports **CPU** seconds per frame (``time.process_time``, one thread: numba and BLAS
limited to 1), split into the frame's preparation (``FrameImages``: distance tables, float
images) and the fit (everything else ``track`` does: the solves, the coarse level, the limb
errors, recovery), after a 2-frame warm-up that loads the numba caches. Accuracy is
``bench_tracker``'s columns plus the frames with a limb more than 10 cm off
(``accuracy.limb_offsets_m``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CLIP_NAMES = ("cmu_01_01", "cmu_131_01", "cmu_martial_acrnn_04", "cmu_salsa_acrnn_10")
LOST_M = 0.1


def render(name: str, frames: int, width: int, path: Path) -> None:
    """The clip's frames as ``bench_tracker.capture`` renders them, saved to ``path`` (.npz)."""
    from bench_tracker import CLIPS, capture

    clip, start, sfps = next(c for c in CLIPS if c[0].removesuffix(".bvh") == name)
    cap, _ = capture(clip, start, sfps, 1, width)
    import dataclasses

    from kinehull_plugins.studio.capture import StudioCapture

    cap = StudioCapture(dataclasses.replace(cap.spec, frames=frames))
    rendered = [cap.render_frame(k)[:2] for k in range(len(cap))]
    np.savez(path, images=np.stack([r[0] for r in rendered]), masks=np.stack([r[1] for r in rendered]))


def child(name: str, frames: int, width: int, path: str, recovery: bool = True) -> dict:
    """Track the saved frames with this process's tree (see the module doc); one result dict."""
    import dataclasses

    from bench_tracker import CLIPS, accuracy_row, capture

    from kinehull_plugins.aligner.frames import FrameImages
    from kinehull_plugins.studio.capture import StudioCapture
    from kinehull_plugins.tracker.accuracy import limb_offsets_m
    from kinehull_plugins.tracker.model import studio_model
    from kinehull_plugins.tracker.recovery import RecoveryOptions
    from kinehull_plugins.tracker.track import TrackOptions, track

    clip, start, sfps = next(c for c in CLIPS if c[0].removesuffix(".bvh") == name)
    cap = StudioCapture(dataclasses.replace(capture(clip, start, sfps, 1, width)[0].spec, frames=frames))
    with np.load(path) as data:  # read once: an .npz member is read from the file at each access
        images, masks = data["images"], data["masks"]
    model = studio_model(cap.subject, 400, light=cap.spec.light)
    prep = [0.0]

    class Frames:  # prepared when the tracker reaches each, the preparation's CPU time counted apart
        def __len__(self) -> int:
            return frames

        def __getitem__(self, k: int) -> FrameImages:
            if k >= frames:
                raise IndexError(k)
            t0 = time.process_time()
            out = FrameImages(tuple(cap.cameras), images[k], masks[k], cap.frame_names[k])
            prep[0] += time.process_time() - t0
            return out

    options = TrackOptions(recovery=RecoveryOptions(enabled=recovery))
    track(model, [Frames()[k] for k in range(2)], cap.poses[0], options)  # numba caches
    prep[0] = 0.0
    t0 = time.process_time()
    res = track(model, Frames(), cap.poses[0], options)
    total = (time.process_time() - t0) / frames
    _, off = limb_offsets_m(model.tree, res.poses, cap.subject.tree, cap.poses, model.tips())
    return {
        **accuracy_row(model, res.poses, cap),
        "lost frames": int((off > LOST_M).any(axis=1).sum()),
        "recoveries": len(res.recoveries),
        "evals/frame": float(res.n_evals[1:].mean()),
        "prep s/frame": prep[0] / frames,
        "fit s/frame": total - prep[0] / frames,
        "s/frame": total,
        "ms/eval": 1000 * (total - prep[0] / frames) / max(float(res.n_evals.mean()), 1.0),
    }


def run(
    base: str, clips: list[str], frames: int, width: int, repeats: int, tree_dir: Path = ROOT, recovery: bool = True
) -> list[dict]:
    """One row per clip, tree and repeat (see the module doc); tree_dir: "this tree" (a folder
    with framework/, plugins/, benchmarks/: a copy lets the working tree change meanwhile);
    recovery: lost-limb recovery on."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "base"
        tree.mkdir()
        archive = subprocess.run(
            ["git", "archive", base, "framework", "plugins", "benchmarks"], cwd=ROOT, capture_output=True, check=True
        )
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
        # each child imports its own tree's bench_tracker (the capture, the accuracy columns)
        paths = {
            "base": os.pathsep.join(str(tree / d) for d in ("plugins", "framework", "benchmarks")),
            "this tree": os.pathsep.join(str(tree_dir / d) for d in ("plugins", "framework", "benchmarks")),
        }
        for name in clips:
            npz = Path(tmp) / f"{name}.npz"
            render(name, frames, width, npz)
        for _ in range(repeats):
            for name in clips:
                # Both trees at once, each in its own process: they share whatever load the
                # machine has while they run (one after the other, the load changed between them).
                cmd = [
                    sys.executable,
                    __file__,
                    "--child",
                    name,
                    str(frames),
                    str(width),
                    str(Path(tmp) / f"{name}.npz"),
                    str(int(recovery)),
                ]
                procs = {
                    label: subprocess.Popen(
                        cmd,
                        env={**env, "PYTHONPATH": path},
                        stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE,
                        text=True,
                        cwd=ROOT,
                    )  # fmt: skip
                    for label, path in paths.items()
                }
                for label, proc in procs.items():
                    stdout, stderr = proc.communicate()
                    if proc.returncode:
                        raise RuntimeError(f"{label} on {name} failed:\n{stderr}")
                    row = {
                        "clip": name,
                        "tree": base if label == "base" else label,
                        **json.loads(stdout.splitlines()[-1]),
                    }
                    out.append(row)
                    print(_line(row), flush=True)
    return out


def timing_rows(table: list[dict], width: int, recovery: bool = True) -> list[dict]:
    """Per clip: this tree's median CPU s/frame (preparation included) against the base's."""
    rows = []
    for name in dict.fromkeys(r["clip"] for r in table):
        mine = [r["s/frame"] for r in table if r["clip"] == name and r["tree"] == "this tree"]
        base = [r for r in table if r["clip"] == name and r["tree"] != "this tree"]
        t, a = float(np.median(mine)), float(np.median([r["s/frame"] for r in base]))
        rows.append(
            {
                "stage": f"tracker/hierarchical (defaults, recovery {'on' if recovery else 'off'})",
                "size": f"{name}, 8x{width}x{width * 3 // 4}, CPU per frame incl. FrameImages",
                "time_s": t,
                "anchor": f"the tracker at {base[0]['tree']}",
                "anchor_time_s": a,
                "ratio": a / t,
            }
        )
    return rows


def rows(quick: bool) -> list[dict]:
    clips, frames = (["cmu_131_01"], 10) if quick else (list(CLIP_NAMES), 40)
    return timing_rows(run("bcde8f1", clips, frames, 320, 1), 320)


def _fmt(v: object) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _line(row: dict) -> str:
    return "| " + " | ".join(_fmt(v) for v in row.values()) + " |"


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        sys.path.remove(str(HERE))  # this tree's benchmarks/: the child's own come from PYTHONPATH
        name, frames, width, path = sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
        print(json.dumps(child(name, frames, width, path, bool(int(sys.argv[6])))))
        sys.exit(0)
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", default="bcde8f1", help="the revision to compare with (git)")
    ap.add_argument("--clips", nargs="+", default=list(CLIP_NAMES), choices=CLIP_NAMES)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="10 frames of cmu_131_01")
    ap.add_argument("--tree", type=Path, default=ROOT, help="this tree's folder (default: the checkout)")
    ap.add_argument("--no-recovery", action="store_true", help="lost-limb recovery off in both trees")
    args = ap.parse_args()
    if args.quick:
        args.clips, args.frames = ["cmu_131_01"], 10
    t0 = time.perf_counter()
    table = run(args.base, args.clips, args.frames, args.width, args.repeats, args.tree, not args.no_recovery)
    print("\n| " + " | ".join(table[0]) + " |")
    print("|" + "---|" * len(table[0]))
    for row in table:
        print(_line(row))
    print()
    for row in timing_rows(table, args.width, not args.no_recovery):
        print(", ".join(f"{k}={_fmt(v)}" for k, v in row.items()))
    print(f"total {time.perf_counter() - t0:.0f} s")
