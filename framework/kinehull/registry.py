"""Plugin discovery (pluggy + entry points) and the table of what plugins register: stage kinds and
stage variants.

Each plugin loads on its own. One that fails to import, whose hook raises, or that registers
something invalid is left out whole (what it registered is undone), reported once through ``warn``
and kept in ``Registry.broken``; the others load as if it were not installed. A lookup of a variant
or kind it provided says that it failed to load, and why.
"""

from __future__ import annotations

import argparse
import functools
import sys
import typing
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import pluggy

from kinehull import hookspec
from kinehull.stage import Slot, Stage


class RegistryError(ValueError):
    """A plugin registered something invalid, or a lookup names an unknown variant."""


@dataclass(frozen=True)
class PluginInfo:
    """Where a plugin comes from: an entry point of an installed distribution, or the caller."""

    name: str  # pluggy's name for it: the entry point's name, or the module's
    entry_point: str = ""  # "name = module:attr"; empty for a plugin passed to load_registry
    dist: str = ""  # the distribution package that declares the entry point
    version: str = ""

    def __str__(self) -> str:
        if not self.entry_point:
            return f"plugin {self.name!r} (passed to load_registry)"
        dist = f"{self.dist} {self.version}".strip() or "(unknown distribution)"
        return f"plugin {dist} (entry point {self.entry_point!r})"


@dataclass(frozen=True)
class BrokenPlugin:
    """A plugin left out: why, and the kinds and variants (``kind/name``) it registered before it failed."""

    plugin: PluginInfo
    error: str  # one line
    kinds: tuple[str, ...] = ()
    stages: tuple[str, ...] = ()

    def __str__(self) -> str:
        return f"{self.plugin} failed to load: {self.error}"


@dataclass(frozen=True)
class Kind:
    name: str
    description: str
    plugin: PluginInfo


def _one_line(exc: BaseException) -> str:
    text = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def warn_stderr(text: str) -> None:
    print(f"kinehull: warning: {text}", file=sys.stderr)


class Registry:
    """Stage kinds by name and stage variants by ``(kind, name)``, filled by every healthy
    plugin's ``kinehull_register_kinds`` and then ``kinehull_register_stages``."""

    def __init__(
        self,
        pm: pluggy.PluginManager,
        plugins: dict[str, PluginInfo],
        broken: list[BrokenPlugin],
        warn: Callable[[str], None] = warn_stderr,
    ) -> None:
        self.pm = pm
        self.plugins = plugins  # loaded, by pluggy name, in load order
        self.broken = list(broken)
        self._warn = warn
        self._kinds: dict[str, Kind] = {}
        self._stages: dict[tuple[str, str], tuple[type[Stage], PluginInfo]] = {}
        self._each_plugin("kinehull_register_kinds", self._add_kind)
        self._each_plugin("kinehull_register_stages", self._add_stage)

    def _each_plugin(self, hook: str, add: Callable[..., None]) -> None:
        """Call ``hook`` of each healthy plugin with ``register`` = ``add`` bound to the plugin; a
        plugin whose hook raises (a RegistryError from ``add`` too) is undone and left out."""
        for name, info in list(self.plugins.items()):
            kinds, stages = dict(self._kinds), dict(self._stages)
            claimed: list[str] = []
            try:
                for impl in getattr(self.pm.hook, hook).get_hookimpls():
                    if impl.plugin_name == name:
                        args = {"register": functools.partial(add, info, claimed)}
                        impl.function(*(args[a] for a in impl.argnames))
            except Exception as exc:
                self._kinds, self._stages = kinds, stages
                where = "" if isinstance(exc, RegistryError) else f"{hook} raised "
                self._fail(
                    info,
                    f"{where}{_one_line(exc)}",
                    tuple(c for c in claimed if "/" not in c),
                    tuple(c for c in claimed if "/" in c),
                )

    def _fail(self, info: PluginInfo, error: str, kinds: tuple[str, ...] = (), stages: tuple[str, ...] = ()) -> None:
        del self.plugins[info.name]
        self.pm.unregister(name=info.name)
        self.broken.append(failure := BrokenPlugin(info, error, kinds, stages))
        self._warn(f"{failure}; left out")

    def _add_kind(self, plugin: PluginInfo, claimed: list[str], name: str, description: str) -> None:
        if not isinstance(name, str) or not name or "/" in name or name.split() != [name]:
            raise RegistryError(f"stage kind {name!r}: a kind's name is one word without '/'")
        claimed.append(name)
        if not isinstance(description, str) or not description.strip():
            raise RegistryError(f"stage kind {name!r}: the description must be a non-empty string")
        known = self._kinds.get(name)
        if known is not None and known.description != description:
            raise RegistryError(
                f"stage kind {name!r} declared twice with different descriptions: by {known.plugin} "
                f"({known.description!r}) and by {plugin} ({description!r})"
            )
        self._kinds.setdefault(name, Kind(name, description, plugin))

    def _add_stage(self, plugin: PluginInfo, claimed: list[str], stage: type[Stage]) -> None:
        label = getattr(stage, "__qualname__", repr(stage))
        if not (isinstance(stage, type) and issubclass(stage, Stage)):
            raise RegistryError(f"{label}: register() takes a kinehull.stage.Stage subclass")
        for attr in ("kind", "name"):
            if not isinstance(getattr(stage, attr, None), str):
                raise RegistryError(f"{label}: stage class must set '{attr}'")
        claimed.append(stage.key())
        if stage.kind not in self._kinds:
            raise RegistryError(f"{label}: unknown stage kind {stage.kind!r} (known: {', '.join(self._kinds)})")
        key = (stage.kind, stage.name)
        if key in self._stages and self._stages[key][0] is not stage:
            other, by = self._stages[key]
            raise RegistryError(
                f"stage variant {stage.key()} registered twice: {other.__module__}.{other.__qualname__} by {by} "
                f"and {stage.__module__}.{label} by {plugin}"
            )
        for name, f in stage.Params.model_fields.items():
            # TOML has no null: a resolved pipeline leaves None out, which must mean the default.
            if f.default is not None and not f.is_required() and _accepts_none(f.annotation):
                raise RegistryError(
                    f"{stage.key()}: parameter {name!r} accepts None but defaults to "
                    f"{f.default!r}; TOML cannot write None, so its default must be None"
                )
        for field, kind in stage.slots.items():
            if field not in stage.Params.model_fields or kind not in self._kinds:
                raise RegistryError(f"{stage.key()}: slot {field!r} must be a parameter and name a known kind")
        self._stages[key] = (stage, plugin)

    def get(self, kind: str, name: str) -> type[Stage]:
        found = self._stages.get((kind, name))
        if found is not None:
            return found[0]
        for b in self.broken:
            if f"{kind}/{name}" in b.stages or kind in b.kinds and kind not in self._kinds:
                raise RegistryError(f"{kind} plugin {name!r} is not available: {b}")
        if kind not in self._kinds:
            problem = f"unknown stage kind {kind!r} (known: {', '.join(self._kinds)})"
        else:
            problem = f"unknown {kind} plugin {name!r} (known {kind} plugins: {', '.join(self.names(kind)) or 'none'})"
        if self.broken:
            problem += "; it may come from a plugin that failed to load: " + "; ".join(map(str, self.broken))
        raise RegistryError(problem)

    def kinds(self) -> dict[str, Kind]:
        """Every registered kind, by name, in registration order."""
        return dict(self._kinds)

    def parameter_names(self, kind: str, name: str) -> set[str] | None:
        """The parameter names of variant ``kind/name``, or None if it is not registered."""
        found = self._stages.get((kind, name))
        return None if found is None else set(found[0].Params.model_fields)

    def slot_defaults(self, kind: str, name: str) -> dict[str, tuple[str, dict[str, Any]]] | None:
        """Per slot of variant ``kind/name``: the slot's kind and its default table (``{"plugin":
        ..., <its parameters>}``, empty when the slot has no default); None if it is not registered."""
        found = self._stages.get((kind, name))
        if found is None:
            return None
        return slot_tables(found[0])

    def names(self, kind: str) -> list[str]:
        return sorted(n for k, n in self._stages if k == kind)

    def stages(self) -> list[type[Stage]]:
        order = list(self._kinds)
        return [self._stages[k][0] for k in sorted(self._stages, key=lambda k: (order.index(k[0]), k[1]))]

    def add_commands(self, subparsers: argparse._SubParsersAction) -> None:
        """Each healthy plugin's commands; one whose hook raises loses its commands (reported)."""
        for name, info in list(self.plugins.items()):
            try:
                for impl in self.pm.hook.kinehull_add_commands.get_hookimpls():
                    if impl.plugin_name == name:
                        args = {"subparsers": subparsers}
                        impl.function(*(args[a] for a in impl.argnames))
            except Exception as exc:
                self._fail(info, f"kinehull_add_commands raised {_one_line(exc)}")

    def distributions(self) -> dict[str, str]:
        """Distributions and versions of the loaded plugins, for the run record."""
        return {p.dist: p.version for p in self.plugins.values() if p.dist}


def slot_tables(stage: type[Stage]) -> dict[str, tuple[str, dict[str, Any]]]:
    """Per slot of ``stage``: the slot's kind and its default table (``{"plugin": ..., <its
    parameters>}``, empty when the slot has no default)."""
    out = {}
    for field_name, slot_kind in stage.slots.items():
        default = stage.Params.model_fields[field_name].default
        out[field_name] = (slot_kind, {"plugin": default.plugin, **default.params} if isinstance(default, Slot) else {})
    return out


def _accepts_none(annotation: Any) -> bool:
    return annotation is type(None) or type(None) in typing.get_args(annotation)


def load_plugins(
    extra_plugins: tuple[Any, ...] = (),
) -> tuple[pluggy.PluginManager, dict[str, PluginInfo], list[BrokenPlugin]]:
    """A plugin manager with every installed ``kinehull.plugins`` entry point that loads, plus
    ``extra_plugins``; the loaded plugins' origins, and those that failed to import or register."""
    pm = pluggy.PluginManager(hookspec.PROJECT)
    pm.add_hookspecs(hookspec)
    plugins: dict[str, PluginInfo] = {}
    broken: list[BrokenPlugin] = []

    def add(info: PluginInfo, load: Callable[[], object]) -> None:
        try:
            _register(pm, load(), info.name)
        except Exception as exc:
            broken.append(BrokenPlugin(info, _one_line(exc)))
        else:
            plugins[info.name] = info

    for ep in metadata.entry_points(group=hookspec.ENTRY_POINT_GROUP):
        dist = ep.dist
        where = f"{ep.name} = {ep.value}"
        add(PluginInfo(ep.name, where, dist.name if dist else "", dist.version if dist else ""), ep.load)
    for plugin in extra_plugins:
        add(PluginInfo(pm.get_canonical_name(plugin)), functools.partial(_given, plugin))
    return pm, plugins, broken


def _given(plugin: object) -> object:
    return plugin


def _register(pm: pluggy.PluginManager, plugin: object, name: str) -> None:
    """Register ``plugin`` as ``name`` whole, or not at all."""
    if pm.has_plugin(name) or pm.is_registered(plugin):
        raise RegistryError(f"a plugin named {name!r}, or this very object, is already loaded")
    try:
        pm.register(plugin, name=name)
        pm.check_pending()  # a hook this kinehull does not know
    except BaseException:
        if pm.is_registered(plugin):  # pluggy may have registered some of its hooks
            pm.unregister(plugin)
        raise


def load_registry(extra_plugins: tuple[Any, ...] = (), warn: Callable[[str], None] = warn_stderr) -> Registry:
    """The registry of all installed plugins (and ``extra_plugins``, e.g. a test's own module).
    Each plugin left out is reported once through ``warn`` (default: one line on stderr)."""
    pm, plugins, broken = load_plugins(extra_plugins)
    for failure in broken:
        warn(f"{failure}; left out")
    return Registry(pm, plugins, broken, warn)


def package_versions() -> dict[str, str]:
    """Versions of kinehull's runtime dependencies, for the run record."""
    out = {}
    for name in ("kinehull", "numpy", "scipy", "opencv-python-headless", "pluggy", "pydantic", "rerun-sdk", "mcap"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
