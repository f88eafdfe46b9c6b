"""Opening a run's ``run.rrd`` in the rerun viewer, with rerun's usage analytics off."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def viewer_env() -> dict[str, str]:
    """Environment for viewer processes: a kinehull-owned rerun config dir with analytics disabled.

    rerun keeps its analytics switch in its config dir (``$XDG_CONFIG_HOME/rerun`` on Linux);
    pointing our own processes at a private one turns analytics off for them without touching the
    user's own rerun settings.
    """
    env = dict(os.environ)
    config = Path(env.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "kinehull" / "rerun-config"
    env["XDG_CONFIG_HOME"] = str(config)
    analytics = config / "rerun" / "analytics.json"
    if not analytics.exists():
        config.mkdir(parents=True, exist_ok=True)
        subprocess.run(
            [sys.executable, "-m", "rerun", "analytics", "disable"],
            env=env,
            check=False,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    return env


def has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def view_command(rrd: Path, web: bool, port: int) -> list[str]:
    base = [sys.executable, "-m", "rerun"]
    if web:
        return [*base, "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(port), str(rrd)]
    return [*base, str(rrd)]
