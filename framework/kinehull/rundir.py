"""The run directory: one writer at a time, and an earlier run replaced only by a complete new one.

A run into a folder that holds an earlier run is written beside it, in ``<out>.partial``, and
swapped in only when it has finished; until then the earlier run is untouched. A run that fails
or is interrupted stays in ``<out>.partial``, readable, and the earlier run is kept. A run into a
new or empty folder is written in place. A lock (``.<out>.lock`` beside the folder) keeps two
runs out of one folder at the same time.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO

RUN_FILES = ("run.mcap", "run.rrd", "pipeline.toml", "artifacts")
PARTIAL_SUFFIX = ".partial"


class RunDirError(ValueError):
    """The output folder cannot take a run; names the folder and why."""


def is_run_dir(path: Path) -> bool:
    return (path / "run.mcap").is_file()


def run_file_owner(path: Path) -> Path | None:
    """The run folder that ``path`` lies in (itself or a parent holding ``run.mcap``), if any."""
    for folder in [path, *path.parents]:
        if folder.is_dir() and is_run_dir(folder):
            return folder
    return None


@dataclass
class RunDir:
    """Where a run writes (``path``) and where it ends up (``final``); ``replaces`` describes the
    earlier run that a successful finish replaces (None when written in place)."""

    final: Path
    path: Path
    replaces: str | None

    def commit(self, log: Callable[[str], None]) -> None:
        """Move a finished run from beside the earlier one into its place."""
        if self.path == self.final:
            return
        # Files that are not a run's (notes someone put there) move into the new run.
        for entry in self.final.iterdir():
            if entry.name not in RUN_FILES:
                entry.rename(self.path / entry.name)
        swap_in(self.path, self.final)
        log(f"replaced the earlier run in {self.final} ({self.replaces})")


def swap_in(new: Path, final: Path) -> None:
    """Put the finished folder ``new`` in the place of ``final``, deleting what was there. Two
    renames: at no moment is there a half-written ``final``, and if this process dies between
    them both folders are still on disk."""
    old = final.with_name(f".{final.name}.replaced-{os.getpid()}")
    if final.exists():
        final.rename(old)
    new.rename(final)
    shutil.rmtree(old, ignore_errors=True)


def _lock_path(out: Path) -> Path:
    return out.parent / f".{out.name}.lock"


def _try_lock(handle: IO[str]) -> bool:
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        try:
            msvcrt.locking(handle.fileno(), msvcrt.LK_NBLCK, 1)  # type: ignore[attr-defined]
        except OSError:
            return False
        return True
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def _clear_partial(partial: Path) -> None:
    """Empty the staging folder of an earlier failed run (refusing anything else found there)."""
    if not partial.exists():
        return
    if not partial.is_dir():
        raise RunDirError(f"{partial}: exists and is not a folder; move it away (kinehull writes new runs there)")
    foreign = sorted(p.name for p in partial.iterdir() if p.name not in RUN_FILES)
    if foreign:
        raise RunDirError(f"{partial}: holds files that are not a kinehull run's ({', '.join(foreign[:3])}); move it")
    shutil.rmtree(partial)


def _unstarted(out: Path) -> bool:
    """Empty, or what a run leaves that stopped before recording anything (a pipeline.toml and an
    empty artifacts/): nothing anyone would miss."""
    entries = list(out.iterdir())
    artifacts = out / "artifacts"
    return all(p.name in ("pipeline.toml", "artifacts") for p in entries) and not (
        artifacts.is_dir() and any(artifacts.iterdir())
    )


def _describe(out: Path) -> str:
    stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime((out / "run.mcap").stat().st_mtime))
    return f"written {stamp}"


def _plan(out: Path) -> RunDir:
    if out.exists() and not out.is_dir():
        raise RunDirError(f"{out}: is a file, not a folder; choose another --out")
    if not out.exists() or _unstarted(out):
        shutil.rmtree(out, ignore_errors=True)
        return RunDir(out, out, None)
    if not is_run_dir(out):
        raise RunDirError(f"{out}: not empty and not a kinehull run directory; choose a new --out")
    partial = out.with_name(out.name + PARTIAL_SUFFIX)
    _clear_partial(partial)
    return RunDir(out, partial, _describe(out))


@contextmanager
def claim_run_dir(out: Path, log: Callable[[str], None] = print) -> Iterator[RunDir]:
    """Lock ``out`` for one run and yield where to write it; on a normal exit the run is moved
    into ``out``; on an exception the earlier run there (if any) is kept, and this one stays
    where it was written. Raises RunDirError naming the folder when it cannot take a run."""
    out = Path(out)
    if not out.name:  # "." or "/": the folder's own name is needed for the files beside it
        out = out.resolve()
    if out.parent != out and out.parent.exists() and not out.parent.is_dir():
        raise RunDirError(f"{out.parent}: is a file, so {out} cannot be a folder; choose another --out")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        handle = open(_lock_path(out), "a+")  # noqa: SIM115 - held for the whole run
    except OSError as exc:
        raise RunDirError(f"{out}: cannot write here ({exc.strerror or exc})") from None
    try:
        if not _try_lock(handle):
            handle.seek(0)
            owner = handle.read().strip() or "another process"
            raise RunDirError(
                f"{out}: another kinehull run ({owner}) is writing here; wait for it or choose another --out"
            )
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()}")
        handle.flush()
        plan = _plan(out)
        try:
            (plan.path / "artifacts").mkdir(parents=True)
        except OSError as exc:
            raise RunDirError(f"{plan.path}: cannot write here ({exc.strerror or exc})") from None
        if plan.replaces:
            log(
                f"{out} holds an earlier run ({plan.replaces}): writing beside it in {plan.path}, "
                "to replace it once this run is complete"
            )
        try:
            yield plan
        except BaseException as exc:
            kept = f"; the earlier run in {out} is kept" if plan.replaces else ""
            exc.add_note(f"what was recorded up to the failure is in {plan.path}{kept}")
            raise
        plan.commit(log)
    finally:
        handle.close()


def check_rrd_target(run: Path, out: Path) -> None:
    """Refuse an ``.rrd`` target that would write over a file that is not this run's ``run.rrd``:
    the recording it reads, another run's files, or anything else already there."""
    own = (run / "run.rrd").resolve()
    target = out.resolve()
    if out.suffix != ".rrd":
        raise RunDirError(f"{out}: a rerun recording's name must end in .rrd")
    if out.is_dir():
        raise RunDirError(f"{out}: is a folder; name the .rrd file to write")
    owner = run_file_owner(target.parent)
    if owner is not None and owner.resolve() != run.resolve():
        raise RunDirError(f"{out}: lies in another run ({owner}); kinehull writes into no run but the one it rebuilds")
    if out.exists() and target != own:
        raise RunDirError(f"{out}: already exists and is not {run / 'run.rrd'}; choose a new file")
