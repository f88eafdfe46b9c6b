"""Plugin discovery (pluggy + entry points) and the table of registered stage variants."""

from __future__ import annotations

import argparse
import typing
from importlib import metadata
from typing import Any

import pluggy

from kinehull import hookspec
from kinehull.stage import KINDS, Stage


class RegistryError(ValueError):
    """A plugin registered something invalid, or a lookup names an unknown variant."""


class Registry:
    """Stage variants by ``(kind, name)``, filled by every plugin's ``kinehull_register_stages``."""

    def __init__(self, pm: pluggy.PluginManager) -> None:
        self.pm = pm
        self._stages: dict[tuple[str, str], type[Stage]] = {}
        pm.hook.kinehull_register_stages(register=self.register)

    def register(self, stage: type[Stage]) -> None:
        for attr in ("kind", "name"):
            if not isinstance(getattr(stage, attr, None), str):
                raise RegistryError(f"{stage.__qualname__}: stage class must set '{attr}'")
        if stage.kind not in KINDS:
            raise RegistryError(f"{stage.__qualname__}: unknown stage kind {stage.kind!r} (known: {', '.join(KINDS)})")
        key = (stage.kind, stage.name)
        if key in self._stages and self._stages[key] is not stage:
            raise RegistryError(
                f"stage variant {stage.key()} registered twice ({self._stages[key].__module__} and {stage.__module__})"
            )
        for name, f in stage.Params.model_fields.items():
            # TOML has no null: a resolved pipeline leaves None out, which must mean the default.
            if f.default is not None and not f.is_required() and _accepts_none(f.annotation):
                raise RegistryError(
                    f"{stage.key()}: parameter {name!r} accepts None but defaults to "
                    f"{f.default!r}; TOML cannot write None, so its default must be None"
                )
        for field, kind in stage.slots.items():
            if field not in stage.Params.model_fields or kind not in KINDS:
                raise RegistryError(f"{stage.key()}: slot {field!r} must be a parameter and name a known kind")
        self._stages[key] = stage

    def get(self, kind: str, name: str) -> type[Stage]:
        try:
            return self._stages[(kind, name)]
        except KeyError:
            if kind not in KINDS:
                raise RegistryError(f"unknown stage kind {kind!r} (known: {', '.join(KINDS)})") from None
            known = ", ".join(self.names(kind)) or "none"
            raise RegistryError(f"unknown {kind} plugin {name!r} (known {kind} plugins: {known})") from None

    def parameter_names(self, kind: str, name: str) -> set[str] | None:
        """The parameter names of variant ``kind/name``, or None if it is not registered."""
        stage = self._stages.get((kind, name))
        return None if stage is None else set(stage.Params.model_fields)

    def names(self, kind: str) -> list[str]:
        return sorted(n for k, n in self._stages if k == kind)

    def stages(self) -> list[type[Stage]]:
        return [self._stages[k] for k in sorted(self._stages, key=lambda k: (list(KINDS).index(k[0]), k[1]))]

    def add_commands(self, subparsers: argparse._SubParsersAction) -> None:
        self.pm.hook.kinehull_add_commands(subparsers=subparsers)

    def distributions(self) -> dict[str, str]:
        """Plugin distributions and versions, for the run record."""
        return {dist.project_name: dist.version for _, dist in self.pm.list_plugin_distinfo()}


def _accepts_none(annotation: Any) -> bool:
    return annotation is type(None) or type(None) in typing.get_args(annotation)


def plugin_manager(extra_plugins: tuple[Any, ...] = ()) -> pluggy.PluginManager:
    """A plugin manager with every installed ``kinehull.plugins`` entry point, plus ``extra_plugins``."""
    pm = pluggy.PluginManager(hookspec.PROJECT)
    pm.add_hookspecs(hookspec)
    pm.load_setuptools_entrypoints(hookspec.ENTRY_POINT_GROUP)
    for plugin in extra_plugins:
        pm.register(plugin)
    pm.check_pending()
    return pm


def load_registry(extra_plugins: tuple[Any, ...] = ()) -> Registry:
    """The registry of all installed plugins (and ``extra_plugins``, e.g. a test's own module)."""
    return Registry(plugin_manager(extra_plugins))


def package_versions() -> dict[str, str]:
    """Versions of kinehull's runtime dependencies, for the run record."""
    out = {}
    for name in ("kinehull", "numpy", "scipy", "opencv-python-headless", "pluggy", "pydantic", "rerun-sdk", "mcap"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
