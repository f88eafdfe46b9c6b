"""Progress lines on stderr: redrawn in place on a terminal, every ~10% otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(self, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = self.stream.isatty()
        self._last: dict[tuple[str, str], tuple[float, int]] = {}

    def __call__(self, node: str, desc: str, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        key = (node, desc)
        now = time.monotonic()
        last_t, last_step = self._last.get(key, (0.0, -1))
        step = done * 10 // total
        finished = done >= total
        if self.tty:
            if finished or now - last_t > 0.2:
                bar = "#" * (done * 20 // total)
                end = "\n" if finished else ""
                self.stream.write(f"\r  [{node}] {desc} [{bar:<20}] {done}/{total}{end}")
                self.stream.flush()
                self._last[key] = (now, step)
        elif done > 0 and (step != last_step or finished) and (finished or step != 10):
            self.stream.write(f"  [{node}] {desc} {done}/{total}\n")
            self._last[key] = (now, step)
