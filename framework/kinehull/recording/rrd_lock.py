"""Who is still writing a ``run.rrd``: the rerun writer process holds an exclusive ``flock`` on the
file from the moment it opens it until it is complete. The lock follows the file, not its path,
so it holds when the run's folder is moved into place meanwhile, and it goes with the process.

``kinehull view`` waits on it; ``kinehull rrd`` refuses to rebuild a file still being written.
On systems without ``fcntl`` (Windows) there is no lock, and the command line finishes every
``run.rrd`` before it returns (see ``rrd_process.finish_in_background``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]

SUPPORTED = fcntl is not None


def hold(path: Path) -> int | None:
    """Open (creating) ``path`` and take its exclusive lock; the fd to ``release``. None without fcntl."""
    if fcntl is None:
        return None
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def release(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)  # closing the description drops its flock


def being_written(path: Path) -> bool:
    """Whether a writer process holds ``path``'s lock now."""
    if fcntl is None or not path.is_file():
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


def wait_until_written(path: Path, on_wait: Callable[[], None] = lambda: None) -> None:
    """Return once no writer holds ``path`` (``on_wait`` is called once if one does)."""
    if not being_written(path):
        return
    on_wait()
    assert fcntl is not None
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH)
    finally:
        os.close(fd)
