"""The ``kinehull`` console script. For commands that record a run it first starts the rerun
writer process (``recording.rrd_process``), before this process imports anything heavy, so that
the writer's own start-up (about 0.8 s of imports) runs beside this one's."""

from __future__ import annotations

import sys

#: Commands that record a run.
RECORDING_COMMANDS = ("run", "replay", "demo")


def main() -> int:
    if sys.argv[1:2] and sys.argv[1] in RECORDING_COMMANDS:
        from kinehull.recording import rrd_process

        rrd_process.prestart()
        # This process ends with its run: run.rrd is finished by the writer after it has gone.
        rrd_process.finish_in_background()
    from kinehull.cli import main as cli_main

    return cli_main()
