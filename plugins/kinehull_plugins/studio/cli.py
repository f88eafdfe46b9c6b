"""``kinehull studio render``: render a synthetic capture to disk.

``add_studio_commands(subparsers)`` plugs the command into any argparse CLI; ``main`` runs it alone
(``python -m kinehull_plugins.studio.cli render ...``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path
from typing import get_args

from pydantic import ValidationError

from kinehull.pipeline import format_validation
from kinehull.rundir import swap_in

from .body import JOINT_NAMES
from .noise import NoiseParams
from .texture import StudioLight

ACQUISITION_REFERENCE_MOTION = "turntable:2"

# (flag, NoiseParams field, type, help)
_NOISE_FLAGS = (
    ("--jitter", "boundary_jitter_px", float, "silhouette boundary jitter, pixels (std-dev)"),
    ("--holes", "holes", int, "holes punched in each mask"),
    ("--hole-radius", "hole_radius_px", float, "hole radius, pixels"),
    ("--blobs", "blobs", int, "spurious blobs added to each mask"),
    ("--blob-radius", "blob_radius_px", float, "blob radius, pixels"),
    ("--image-noise", "image_sigma", float, "Gaussian pixel noise, grey levels (std-dev)"),
    ("--color-gain", "color_gain", float, "per-camera colour gain error (relative std-dev)"),
    ("--color-offset", "color_offset", float, "per-camera colour offset error, grey levels (std-dev)"),
    ("--calib-rot", "calib_rotation_deg", float, "calibration rotation error, degrees (std-dev)"),
    ("--calib-trans", "calib_translation_m", float, "calibration camera-centre error, metres (std-dev)"),
    ("--calib-focal", "calib_focal_rel", float, "calibration focal length error (relative std-dev)"),
    ("--drop-rate", "drop_rate", float, "probability that a camera lacks a frame"),
)


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--like",
        metavar="PIPELINE",
        help="take the studio source settings of a pipeline (e.g. rigid_sfs: its frames, size, light), so the "
        "capture is what that pipeline expects; flags given here win",
    )
    p.add_argument(
        "--motion",
        default=None,
        help="turntable[:<deg per frame>] | exercise:<joint> | bvh:<path> (with --acquisition: the reference's "
        f"motion, default {ACQUISITION_REFERENCE_MOTION})",
    )
    p.add_argument("--frames", type=int, help="number of frames (default 25; BVH: at most; acquisition: per capture)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=Path, help="output folder (EasyMocap layout)")
    where.add_argument(
        "--acquisition",
        type=Path,
        help="render a body-model acquisition instead: DIR/reference/ and DIR/<joint>/ (docs/body_model.md)",
    )
    p.add_argument(
        "--joints", nargs="+", default=list(JOINT_NAMES), help="with --acquisition: the joints exercised (default all)"
    )
    p.add_argument("--width", type=int, help="default 320")
    p.add_argument("--height", type=int, help="default 240")
    p.add_argument("--cameras", type=int, help="cameras on the ring (default 8)")
    p.add_argument("--seed", type=int, help="motion and noise randomness (default 0)")
    p.add_argument("--body-seed", type=int, default=0, help="subject proportions and texture")
    p.add_argument("--fps", type=float, default=None, help="BVH: output frame rate (default the file's)")
    p.add_argument("--start", type=int, help="BVH: first source frame (default 0)")
    p.add_argument("--source-fps", type=float, default=None, help="BVH: override the file's frame rate")
    p.add_argument("--body-height", type=float, default=1.75, help="subject height, metres")
    p.add_argument("--build", type=float, default=1.0, help="subject girth factor")
    p.add_argument("--distortion", type=float, default=None, help="radial k1 of every camera (default none)")
    p.add_argument("--light", choices=get_args(StudioLight), help="shading: Lambertian (default) or pure albedo")
    p.add_argument(
        "--background",
        choices=("default", "plate"),
        default="default",
        help="default: plain backdrops; plate: a textured floor and wall, written to background/<cam>.png too",
    )
    p.add_argument("--shadows", type=float, default=0.0, help="plate: soft floor shadow strength 0..1 (default 0)")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace a non-empty --out (the new capture replaces it whole, once rendered)",
    )
    g = p.add_argument_group("noise (all off by default)")
    for flag, name, typ, help_ in _NOISE_FLAGS:
        g.add_argument(
            flag,
            dest=name,
            type=typ,
            metavar=typ.__name__.upper(),
            help=f"{help_} (default {getattr(NoiseParams(), name)})",
        )


def add_studio_commands(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``studio render`` to an argparse subparsers object; returns the ``studio`` parser.

    The render parser sets ``func=run_render``.
    """
    studio = subparsers.add_parser("studio", help="synthetic capture studio")
    sub = studio.add_subparsers(dest="studio_command", metavar="COMMAND", required=True)
    render = sub.add_parser("render", help="render a synthetic multi-camera capture with ground truth")
    _configure(render)
    render.set_defaults(func=run_render)
    return studio


def like_settings(pipeline: str) -> dict:
    """The parameters of a pipeline's studio source node (``--like rigid_sfs``), as the stage takes them."""
    from kinehull.pipeline import PipelineError, pipeline_path, read_pipeline_file

    path = pipeline_path(pipeline)
    raw = read_pipeline_file(path)
    studio = [n for n in raw.get("nodes", {}).values() if n.get("kind") == "source" and n.get("plugin") == "studio"]
    if len(studio) != 1:
        raise PipelineError(f"--like {pipeline}: {path} has {len(studio)} studio source nodes, not one")
    return dict(studio[0].get("params", {}))


def spec_from_args(args: argparse.Namespace):
    """The StudioSpec the parsed arguments describe (validated as the ``studio`` source's parameters,
    so the command and the pipeline stage render the same capture from the same values)."""
    from kinehull_plugins.sources.studio import StudioParams

    given = {
        k: getattr(args, k)
        for k in ("motion", "frames", "width", "height", "cameras", "seed", "fps", "start", "source_fps", "light")
        if getattr(args, k) is not None
    }
    if args.distortion is not None:
        given["distortion"] = args.distortion
    values = {**(like_settings(args.like) if args.like else {}), **given}
    if "motion" not in values and args.acquisition:
        values["motion"] = ACQUISITION_REFERENCE_MOTION
    if "motion" not in values:
        raise ValueError("--motion is required (or --like PIPELINE, or an --acquisition)")
    noise = {
        **values.pop("noise", {}),
        **{n: getattr(args, n) for _, n, _, _ in _NOISE_FLAGS if getattr(args, n) is not None},
    }
    return StudioParams.model_validate(
        {
            **values,
            "background": args.background,
            "shadows": args.shadows,
            # Plain values, not dataclass instances: pydantic validates those (NaN refused), not instances.
            "body": {"height": args.body_height, "build": args.build, "seed": args.body_seed},
            "noise": noise,
        }
    ).spec()


def _refuse_out(out: Path, force: bool, what: str, marker: str) -> str | None:
    """Why ``out`` may not be (re)written with a ``what`` (marked by the file or folder ``marker``), or None."""
    if out.exists() and not out.is_dir():
        return f"{out} is a file, not a folder"
    if out.exists() and any(out.iterdir()):
        if not (out / marker).exists():
            return f"{out} is not empty and holds no {what} ({marker}); choose a new folder"
        if not force:
            return f"{out} holds a{'n' if what[0] in 'aeiou' else ''} {what} (use --force to replace it)"
    return None


def run_render(args: argparse.Namespace) -> int:
    """Render the capture (or acquisition) described by args; 0 on success, 2 on a bad request."""
    from .acquisition import REFERENCE, AcquisitionError, acquisition_specs, write_acquisition
    from .capture import StudioCapture, write_dataset

    acquisition = args.acquisition is not None
    out: Path = args.acquisition if acquisition else args.out
    refusal = _refuse_out(
        out,
        args.force,
        "acquisition" if acquisition else "capture",
        REFERENCE if acquisition else "intri.yml",
    )
    if refusal:
        print(f"studio render: {refusal}", file=sys.stderr)
        return 2
    try:
        spec = spec_from_args(args)
        specs = acquisition_specs(spec, args.joints) if acquisition else {"": spec}
        capture = StudioCapture(next(iter(specs.values())))
    except ValidationError as exc:
        print(f"studio render: {format_validation(exc)}", file=sys.stderr)
        return 2
    except (ValueError, OSError, AcquisitionError) as exc:
        print(f"studio render: {exc}", file=sys.stderr)
        return 2
    n_cams = len(capture.cameras)
    what = f"acquisition of {len(specs)} captures ({', '.join(specs)})" if acquisition else spec.motion
    size = f"{spec.width}x{spec.height}"
    print(f"studio render: {what}, {len(capture)} frames x {n_cams} cameras at {size} -> {out}")
    t0 = time.perf_counter()

    def progress(name: str, k: int, n: int) -> None:
        where = f"{name} " if name else ""
        print(f"  {where}frame {k + 1}/{n}  {time.perf_counter() - t0:.1f} s", flush=True)

    # Rendered beside the old one and swapped in whole: no frames of an earlier one survive.
    partial = out.with_name(out.name + ".partial")
    try:
        shutil.rmtree(partial, ignore_errors=True)
        if acquisition:
            write_acquisition(specs, partial, progress)
        else:
            write_dataset(capture, partial, lambda k, n: progress("", k, n))
        swap_in(partial, out)
    except OSError as exc:
        print(f"studio render: cannot write {out}: {exc}", file=sys.stderr)
        return 2
    print(f"studio render: done in {time.perf_counter() - t0:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kinehull-studio")
    add_studio_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["studio", *(argv if argv is not None else sys.argv[1:])])
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
