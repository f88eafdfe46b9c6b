"""The whole plugin contract. A plugin is any module or object with these hooks, found through the
``kinehull.plugins`` entry-point group (the built-in ``kinehull_plugins`` uses the same door, for
its stage kinds too).

Each plugin is loaded on its own: one that fails to import, whose hook raises, or that registers
something invalid is left out whole, reported once, and the others still load (``registry``)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from kinehull.stage import Stage

PROJECT = "kinehull"
ENTRY_POINT_GROUP = "kinehull.plugins"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def kinehull_register_kinds(register: Callable[[str, str], None]) -> None:
    """Call ``register(name, description)`` for every stage kind the plugin introduces. Every
    plugin's kinds are registered before any stage variant, so a variant (or a slot) may be of a
    kind another plugin declares. Declaring a kind again with the same description is allowed."""


@hookspec
def kinehull_register_stages(register: Callable[[type[Stage]], None]) -> None:
    """Call ``register(StageClass)`` for every stage variant the plugin provides."""


@hookspec
def kinehull_add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add sub-commands to the ``kinehull`` CLI; set ``func=callable(args) -> int`` on each parser."""
