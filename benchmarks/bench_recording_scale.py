"""Recording cost against sequence length: ``kinehull run pipelines/visual_hull.toml --data DIR`` on
a 10-camera 1624x1224 capture in the EasyMocap layout (JPEG images, PNG masks), for 10, 40 (and
with quick=False 100, 400) frames. The hull carves one frame, so the work is the same at every
length: what grows is what recording the sequence costs.

Each run is a subprocess (``python -c`` calling the console script's ``launch.main``, as
``kinehull run`` does), with the real recorder or with a no-op one (the baseline, as in
bench_recording.py), interleaved. Per run it measures the wall time of the subprocess and the peak
resident memory (VmHWM) of the run's process and of its rerun writer process, read from /proc at
the end of the run (the writer is still alive then, idle for a next run), and the CPU seconds
recording adds in each process (recorded minus baseline run: steadier than wall time on a busy
machine).

The capture is built under /tmp from a few rendered studio frames, hard-linked to make the rest,
and removed afterwards. The last column says whether the run recorded the sequence by reference
to its files or with its pixels (the EasyMocap source decides: see docs/recording.md).

    .venv/bin/python benchmarks/bench_recording_scale.py [--frames 10 40 100 400] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "visual_hull.toml"
WIDTH, HEIGHT, CAMERAS, RENDERED = 1624, 1224, 10, 3

#: The run, as ``kinehull run`` does it; the no-op recorder swapped in for the baseline. Writes the
#: peak memory of this process and of its rerun writer processes to argv[1] as JSON.
DRIVER = r"""
import json, os, sys, time
from pathlib import Path
out, record, argv = sys.argv[1], sys.argv[2] == "1", sys.argv[3:]
sys.argv = ["kinehull", *argv]
sys.path.insert(0, {bench!r})
from kinehull import launch
from kinehull.recording import rrd_process
import kinehull.runner
if not record:
    from bench_recording import NullRecorder
    kinehull.runner.RunRecorder = NullRecorder
code = launch.main()
returned_at = time.time()

def hwm_mb(pid):
    for line in Path(f"/proc/{{pid}}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return 0.0

def cpu_s(pid):
    fields = Path(f"/proc/{{pid}}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

stats = {{"code": code, "run_mb": hwm_mb("self"), "run_cpu_s": cpu_s("self"), "returned_at": returned_at}}
# The console command leaves its writer to finish run.rrd: wait for it, and take its peak memory
# and CPU time from the kernel's account of the exited child.
idle = [w._proc.pid for w in rrd_process._idle]
writer_mb, writer_cpu = [hwm_mb(pid) for pid in idle], [cpu_s(pid) for pid in idle]
for pid in rrd_process.detached:
    _, _, usage = os.wait4(pid, 0)
    writer_mb.append(usage.ru_maxrss / 1024)
    writer_cpu.append(usage.ru_utime + usage.ru_stime)
stats |= {{"writer_mb": max(writer_mb, default=0.0), "writer_cpu_s": sum(writer_cpu), "ready_at": time.time()}}
Path(out).write_text(json.dumps(stats))
"""


def build_capture(root: Path, frames: int) -> Path:
    """An EasyMocap capture of ``frames`` frames under ``root``: RENDERED studio frames, the rest
    hard links to them (frame k is rendered frame k % RENDERED)."""
    from kinehull.io.easymocap import write_calibration, write_view
    from kinehull_plugins.studio.capture import StudioCapture, StudioSpec

    capture = StudioCapture(StudioSpec(frames=RENDERED, width=WIDTH, height=HEIGHT, n_cameras=CAMERAS))
    write_calibration(root, capture.cameras)
    for k in range(RENDERED):
        images, masks, _ = capture.render_frame(k)
        for c, cam in enumerate(capture.cameras):
            write_view(root, cam.name, f"{k:06d}", images[c], masks[c], image_ext=".jpg")
    for k in range(RENDERED, frames):
        for cam in capture.cameras:
            for kind, ext in (("images", ".jpg"), ("masks", ".png")):
                folder = root / kind / cam.name
                os.link(folder / f"{k % RENDERED:06d}{ext}", folder / f"{k:06d}{ext}")
    return root


def subset(full: Path, root: Path, frames: int) -> Path:
    """The first ``frames`` frames of ``full`` as hard links under ``root``."""
    for name in ("intri.yml", "extri.yml"):
        root.mkdir(parents=True, exist_ok=True)
        os.link(full / name, root / name)
    for kind in ("images", "masks"):
        for cam in sorted((full / kind).iterdir()):
            (root / kind / cam.name).mkdir(parents=True)
            for p in sorted(cam.iterdir())[:frames]:
                os.link(p, root / kind / cam.name / p.name)
    return root


def one_run(data: Path, out: Path, record: bool) -> dict:
    """Wall s of the subprocess, and peak MB of the run's and the writer's process."""
    stats = out.with_suffix(".json")
    driver = DRIVER.format(bench=str(Path(__file__).parent))
    cmd = [sys.executable, "-c", driver, str(stats), "1" if record else "0"]
    cmd += ["run", str(PIPELINE), "--data", str(data), "--out", str(out)]
    t0 = time.time()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"run failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    result = json.loads(stats.read_text())
    mcap = out / "run.mcap"
    return {
        # until the command returns (the user has the run); and until run.rrd is complete too
        "wall_s": result["returned_at"] - t0,
        "rrd_ready_s": result["ready_at"] - t0,
        **result,
        "by_reference": record and by_reference(mcap),
        "mcap_mb": mcap.stat().st_size / 2**20 if mcap.exists() else 0.0,
        "rrd_mb": (out / "run.rrd").stat().st_size / 2**20 if (out / "run.rrd").exists() else 0.0,
    }


def by_reference(mcap: Path) -> bool:
    """Whether the run recorded its source's sequence by reference to the files (not its pixels)."""
    from kinehull.artifacts import MultiViewSequence
    from kinehull.recording.mcap_store import read_run

    sequence = read_run(mcap).output("source", "sequence")
    return isinstance(sequence, MultiViewSequence) and sequence.files is not None


def measure(frame_counts: list[int], repeats: int) -> list[dict]:
    """Per frame count: medians of ``repeats`` interleaved recorded/baseline runs."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="kinehull-recscale-", dir="/tmp") as tmp:
        tmp_path = Path(tmp)
        full = build_capture(tmp_path / "full", max(frame_counts))
        for frames in frame_counts:
            data = subset(full, tmp_path / f"data{frames}", frames)
            recorded, baseline = [], []
            for i in range(repeats):
                recorded.append(one_run(data, tmp_path / f"rec{frames}_{i}", True))
                baseline.append(one_run(data, tmp_path / f"base{frames}_{i}", False))
                shutil.rmtree(tmp_path / f"rec{frames}_{i}")
                shutil.rmtree(tmp_path / f"base{frames}_{i}")
            rec_s = statistics.median(r["wall_s"] for r in recorded)
            base_s = statistics.median(b["wall_s"] for b in baseline)
            rows.append(
                {
                    "stage": "visual_hull recorded (10 cams 1624x1224)",
                    "size": f"{frames} frames",
                    "time_s": rec_s,
                    "anchor": "no-op recorder",
                    "anchor_time_s": base_s,
                    "ratio": base_s / rec_s,
                    "overhead": (rec_s - base_s) / rec_s,
                    "rrd_ready_s": statistics.median(r["rrd_ready_s"] for r in recorded),
                    "note": f"overhead {100 * (rec_s - base_s) / rec_s:.0f}% of the recorded run; "
                    f"run.rrd complete after {statistics.median(r['rrd_ready_s'] for r in recorded):.2f} s; "
                    f"peak {max(r['run_mb'] for r in recorded):.0f} MB run + "
                    f"{max(r['writer_mb'] for r in recorded):.0f} MB writer",
                    "run_peak_mb": max(r["run_mb"] for r in recorded),
                    "writer_peak_mb": max(r["writer_mb"] for r in recorded),
                    "baseline_peak_mb": max(b["run_mb"] for b in baseline),
                    # CPU seconds that recording adds (run's process and writer's), steadier than wall time
                    "run_cpu_s": statistics.median(r["run_cpu_s"] - b["run_cpu_s"] for r, b in zip(recorded, baseline)),
                    "writer_cpu_s": statistics.median(
                        r["writer_cpu_s"] - b["writer_cpu_s"] for r, b in zip(recorded, baseline)
                    ),
                    "mcap_mb": recorded[0]["mcap_mb"],
                    "rrd_mb": recorded[0]["rrd_mb"],
                    "sequence_recorded": "by reference" if recorded[0]["by_reference"] else "pixels",
                }
            )
            shutil.rmtree(data)
    return rows


def rows(quick: bool) -> list[dict]:
    return measure([10, 40] if quick else [10, 40, 100, 400], repeats=1 if quick else 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, nargs="+", default=[10, 40, 100, 400])
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    header = (
        "frames",
        "recorded s",
        "baseline s",
        "overhead",
        "run MB",
        "writer MB",
        "baseline MB",
        "mcap MB",
        "rrd MB",
        "run CPU+",
        "writer CPU+",
        "rrd ready s",
        "sequence",
    )
    print("  ".join(f"{h:>11}" for h in header))
    for r in measure(args.frames, args.repeats):
        values = (
            r["size"].split()[0],
            f"{r['time_s']:.2f}",
            f"{r['anchor_time_s']:.2f}",
            f"{100 * r['overhead']:.1f}%",
            f"{r['run_peak_mb']:.0f}",
            f"{r['writer_peak_mb']:.0f}",
            f"{r['baseline_peak_mb']:.0f}",
            f"{r['mcap_mb']:.1f}",
            f"{r['rrd_mb']:.1f}",
            f"{r['run_cpu_s']:.2f}",
            f"{r['writer_cpu_s']:.2f}",
            f"{r['rrd_ready_s']:.2f}",
            r["sequence_recorded"],
        )
        print("  ".join(f"{v:>11}" for v in values), flush=True)


if __name__ == "__main__":
    main()
