"""``kinehull calib convert IN OUT --to FORMAT``: read any calibration kinehull knows, write it in
another format (docs/calibration.md). The files are written aside and moved into OUT only once
they read back with the same projections; a file already in OUT is replaced only with ``--force``.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from kinehull.io import calibration
from kinehull.io.calibration.base import exact_rotations, projection_gap
from kinehull.io.easymocap import camera_size
from kinehull.io.errors import CalibrationError

#: A conversion that moves a projection by more than this is a bug, not a rounding.
ROUND_TRIP_PX = 1e-6
#: How far the source's own printed rotations may be from exact rotations (their projections
#: compared), for a format that can only hold exact ones to accept them.
SOURCE_ROUNDING_PX = 0.01


def add_calib_commands(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    calib = subparsers.add_parser("calib", help="camera calibrations: convert between formats")
    sub = calib.add_subparsers(dest="calib_command", metavar="COMMAND", required=True)
    convert = sub.add_parser(
        "convert",
        help="convert a calibration (a capture folder or a calibration file) to another format",
        description="Reads IN (its format detected, or --from), writes OUT in --to's layout: easymocap "
        "OUT/intri.yml + extri.yml, pose2sim OUT/Calib.toml, colmap OUT/sparse/0/*.txt (.bin with --binary), "
        "metashape OUT/cameras.xml, qualisys OUT/Calib.qca.txt, middlebury OUT/calibration_par.txt.",
    )
    convert.add_argument("input", type=Path, metavar="IN", help="capture folder or calibration file")
    convert.add_argument("output", type=Path, metavar="OUT", help="folder to write into (created)")
    convert.add_argument("--to", required=True, choices=list(calibration.FORMATS), help="output format")
    convert.add_argument(
        "--from", dest="source", default=calibration.AUTO, choices=[calibration.AUTO, *calibration.FORMATS]
    )
    convert.add_argument("--binary", action="store_true", help="colmap: write .bin files instead of .txt")
    convert.add_argument("--force", action="store_true", help="replace calibration files already in OUT")
    convert.set_defaults(func=run_convert)
    return calib


def _sizes(root: Path):  # type: ignore[no-untyped-def]
    """The size of a camera's images under ``root/images/<cam>/`` where there are any."""
    return lambda name: camera_size(root, name) if (root / "images" / name).is_dir() else None


def run_convert(args: argparse.Namespace) -> int:
    src: Path = args.input
    root = src.parent if src.is_file() else src
    calib = calibration.read_calibration(src, args.source, _sizes(root))
    out: Path = args.output
    if out.exists() and not out.is_dir():
        raise CalibrationError(f"{out}: exists and is not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{out.name}.calib-") as tmp:
        try:
            written = calibration.write_calibration(Path(tmp), calib.cameras, args.to, binary=args.binary)
            back = calibration.read_calibration(Path(tmp), args.to, _sizes(root)).cameras
        except CalibrationError as exc:  # name OUT, not the folder aside that is about to go
            raise CalibrationError(str(exc).replace(tmp, str(out))) from None
        exact = exact_rotations(calib.cameras)
        rounding = projection_gap(calib.cameras, exact)
        gap = projection_gap(calib.cameras, back)
        if rounding <= SOURCE_ROUNDING_PX:
            gap = min(gap, projection_gap(exact, back))
        if not gap <= ROUND_TRIP_PX:
            inexact = f" (the source's rotations are {rounding:.3g} px from exact)" if rounding > ROUND_TRIP_PX else ""
            raise CalibrationError(
                f"{out}: the {args.to} files would move projections by {gap:.3g} px; nothing written{inexact}"
            )
        targets = [out / p.relative_to(tmp) for p in written]
        present = [str(t) for t in targets if t.exists()]
        if present and not args.force:
            raise CalibrationError(f"{out}: would replace {', '.join(present)} (--force replaces them)")
        for p, t in zip(written, targets):
            t.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(p, t)
    print(
        f"{calib.path} ({calib.format}, {len(calib.cameras)} cameras) -> {', '.join(map(str, targets))} "
        f"({args.to}; read back within {gap:.1g} px)"
    )
    if rounding > ROUND_TRIP_PX and projection_gap(calib.cameras, back) > ROUND_TRIP_PX:
        print(
            f"note: {calib.path}'s rotations are orthonormal only to their printed digits; {args.to} holds "
            f"the nearest exact rotations, {rounding:.2g} px from the printed ones"
        )
    return 0
