"""Pipeline files (TOML): nodes with a plugin, parameters and wired inputs, validated before any run.

[pipeline]
name = "visual_hull"

[nodes.source]
kind = "source"
plugin = "studio"

[nodes.hull]
kind = "hull"
plugin = "voxel-carving"
inputs = { sequence = "source.sequence" }
params = { resolution = 64 }
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from graphlib import CycleError, TopologicalSorter
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from kinehull.registry import Registry, RegistryError, slot_tables
from kinehull.stage import Params, Slot, Stage


class PipelineError(ValueError):
    """The pipeline file (or an override) is invalid; the message names the node and field."""


class NodeSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    kind: str
    plugin: str
    params: dict[str, Any] = {}
    inputs: dict[str, str] = {}


class PipelineInfo(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = "pipeline"
    description: str = ""
    seed: int = 0


class PipelineSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    pipeline: PipelineInfo = PipelineInfo()
    nodes: dict[str, NodeSpec]


@dataclass
class Node:
    """A validated node: its stage class, parameters and inputs as ``port -> (node, port)``."""

    name: str
    stage: type[Stage]
    params: Params
    inputs: dict[str, tuple[str, str]]

    @property
    def label(self) -> str:
        return f"node {self.name!r} ({self.stage.key()})"


@dataclass
class Pipeline:
    info: PipelineInfo
    nodes: dict[str, Node]
    order: list[str] = field(default_factory=list)

    def downstream(self, start: str) -> list[str]:
        """``start`` and every node that depends on it, in run order."""
        hit = {start}
        for name in self.order:
            if any(src in hit for src, _ in self.nodes[name].inputs.values()):
                hit.add(name)
        return [n for n in self.order if n in hit]

    def to_toml(self) -> str:
        """The resolved pipeline (every parameter, defaults included) as TOML."""
        lines = ["[pipeline]", *(f"{k} = {toml_value(v)}" for k, v in self.info.model_dump().items())]
        for name in self.order:
            node = self.nodes[name]
            lines += [
                "",
                f"[nodes.{_toml_key(name)}]",
                f"kind = {toml_value(node.stage.kind)}",
                f"plugin = {toml_value(node.stage.name)}",
            ]
            if node.inputs:
                wiring = {port: f"{src}.{out}" for port, (src, out) in node.inputs.items()}
                lines.append(f"inputs = {toml_value(wiring)}")
            lines.append(f"params = {toml_value(node.params.model_dump(mode='json'))}")
        return "\n".join(lines) + "\n"


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def toml_value(v: Any) -> str:
    """A value as TOML text (as ``--set`` and pipeline files spell it); PipelineError for None."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")) if not math.isfinite(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON string escapes are valid TOML basic-string escapes
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    if v is None:
        raise PipelineError("TOML has no null: leave the parameter out to get its default")
    raise PipelineError(f"cannot write {type(v).__name__} value {v!r} to TOML")


def read_pipeline_file(path: Path) -> dict[str, Any]:
    """Raw TOML content of a pipeline file."""
    path = Path(path)
    if path.is_dir():
        raise PipelineError(f"{path}: is a folder, not a pipeline file")
    if not path.is_file():
        raise PipelineError(f"{path}: pipeline file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise PipelineError(f"{path}: not a text file (a pipeline file is TOML, UTF-8)") from None
    except OSError as exc:
        raise PipelineError(f"{path}: cannot read the pipeline file ({exc.strerror or exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PipelineError(f"{path}: not valid TOML: {exc}") from None


def parse_value(text: str) -> Any:
    """A command-line value: TOML syntax (``96``, ``0.5``, ``true``, ``[1, 2]``) or else a plain string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


#: ``slots(kind, plugin)``: per slot of a variant, the slot's kind and default table (``Registry.slot_defaults``).
SlotDefaults = Callable[[str, str], dict[str, tuple[str, dict[str, Any]]] | None]


def apply_overrides(
    raw: dict[str, Any],
    overrides: list[str],
    accepts: Callable[[str, str], set[str] | None] | None = None,
    slots: SlotDefaults | None = None,
) -> list[str]:
    """Apply ``node.param=value`` / ``node.plugin=variant`` / ``node.slot.plugin=variant`` /
    ``node.inputs.port=src.port`` (an empty ``src.port`` drops the wire) / ``pipeline.seed=N`` in place.

    accepts(kind, plugin): the parameter names a variant takes (None if unknown). One rule for a
    node's variant and a slot's: when it changes, the parameters set for the old variant (a node's
    file parameters; a slot's file parameters and the slot's defaults, known through ``slots``)
    that the new variant takes are kept and the others dropped, with a warning; without
    ``accepts`` all of them are dropped. Returns the warnings.
    """
    warnings = []
    nodes = raw.setdefault("nodes", {})
    for item in overrides:
        key, sep, text = item.partition("=")
        path = key.strip().split(".")
        if not sep or len(path) < 2 or not all(path):
            raise PipelineError(f"--set {item!r}: expected node.param=value or node.plugin=variant")
        node_name, rest = path[0], path[1:]
        if node_name == "pipeline" and node_name not in nodes:  # ``--set pipeline.seed=3``: the run's seed
            if len(rest) != 1 or rest[0] not in PipelineInfo.model_fields:
                raise PipelineError(f"--set {item!r}: the pipeline table has {', '.join(PipelineInfo.model_fields)}")
            raw.setdefault("pipeline", {})[rest[0]] = parse_value(text.strip())
            continue
        if node_name not in nodes:
            raise PipelineError(f"--set {item!r}: no node {node_name!r} (nodes: {', '.join(nodes)})")
        node = nodes[node_name]
        value = parse_value(text.strip())
        if rest == ["plugin"]:
            if node.get("plugin") != value and node.get("params"):
                known = accepts(node.get("kind", ""), str(value)) if accepts else None
                node["params"], dropped = _kept(node["params"], known)
                if dropped:
                    warnings.append(
                        f"node {node_name!r}: variant changed to {value!r}, which does not take the file "
                        f"parameter(s) {', '.join(dropped)}: {DROPPED}"
                    )
            node["plugin"] = value
        elif rest[0] == "inputs" and len(rest) == 2:
            if text.strip():
                node.setdefault("inputs", {})[rest[1]] = str(value)
            else:  # ``--set node.inputs.port=``: drop the wire (an optional input, or a swapped variant's)
                node.get("inputs", {}).pop(rest[1], None)
        elif rest == ["kind"]:
            raise PipelineError(f"--set {item!r}: a node's kind cannot be changed")
        elif rest[-1] == "plugin":
            warnings += _switch_slot(node, node_name, rest[:-1], value, item, accepts, slots)
        else:
            target = node.setdefault("params", {})
            for part in rest[:-1]:
                target = target.setdefault(part, {})
                if not isinstance(target, dict):
                    raise PipelineError(f"--set {item!r}: {part!r} is not a table of parameters")
            target[rest[-1]] = value
    return warnings


DROPPED = "dropped (set them again with --set)"


def _kept(params: dict[str, Any], known: set[str] | None) -> tuple[dict[str, Any], list[str]]:
    """``params`` without those a new variant does not take (``known``: its parameter names, None:
    not known, so none of them), and the names dropped."""
    dropped = [k for k in params if known is None or k not in known]
    return {k: v for k, v in params.items() if k not in dropped}, dropped


def _switch_slot(
    node: dict[str, Any],
    node_name: str,
    path: list[str],
    value: Any,
    item: str,
    accepts: Callable[[str, str], set[str] | None] | None,
    slots: SlotDefaults | None,
) -> list[str]:
    """Set the plugin of the slot at ``path`` (slot fields from the node down) to ``value`` by the
    node's rule (``apply_overrides``): the slot's table as validation would see it (its defaults
    under the file's and earlier overrides' values) keeps what the new variant takes."""
    kind, plugin = str(node.get("kind", "")), node.get("plugin")
    table = node.setdefault("params", {})
    seen: dict[str, Any] = table  # the table with its defaults merged in, level by level
    defaults: set[str] = set()
    for name in path:
        known_slots = slots(kind, str(plugin)) if slots and plugin is not None else None
        slot = (known_slots or {}).get(name)
        given = table.setdefault(name, {})
        if not isinstance(given, dict):
            raise PipelineError(f"--set {item!r}: {name!r} is not a table of parameters")
        inner = seen.get(name)
        inner = inner if isinstance(inner, dict) else {}
        seen = _refined(slot[1], inner) if slot else inner
        defaults = set(seen) - set(given)
        kind, plugin, table = (slot[0] if slot else ""), seen.get("plugin"), given
    if plugin is None or plugin == value:  # not a change (or the old variant is not known): just set it
        table["plugin"] = value
        return []
    known = accepts(kind, str(value)) if accepts and kind else None
    kept, dropped = _kept({k: v for k, v in seen.items() if k != "plugin"}, known)
    table.clear()
    table.update({"plugin": value, **kept})
    if not dropped:
        return []
    named = [f"{k} (the slot's default)" if k in defaults else k for k in dropped]
    where = ".".join(path)
    return [
        f"node {node_name!r} slot {where!r}: variant changed from {plugin!r} to {value!r}, which does not take "
        f"the parameter(s) {', '.join(named)}: {DROPPED}"
    ]


def replace_source(raw: dict[str, Any], data_dir: Path, registry: Registry | None = None) -> str:
    """Point the pipeline's single source node at data on disk: the source variant's
    ``disk_variant`` (looked up in ``registry``), by default an EasyMocap capture; returns its name."""
    sources = [n for n, spec in raw.get("nodes", {}).items() if spec.get("kind") == "source"]
    if len(sources) != 1:
        raise PipelineError(f"--data needs exactly one source node, the pipeline has {len(sources)}: {sources}")
    node = raw["nodes"][sources[0]]
    variant = "easymocap"
    if registry is not None:
        try:
            variant = registry.get("source", str(node.get("plugin"))).disk_variant or variant
        except RegistryError:
            pass  # an unknown source is reported when the pipeline is built
    node.update(plugin=variant, params={"path": str(data_dir)})
    return sources[0]


def format_validation(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "(root)"
        msg = "unknown parameter" if e["type"] == "extra_forbidden" else e["msg"]
        got = "" if e["type"] in ("extra_forbidden", "missing") else f" (got {e.get('input')!r})"
        parts.append(f"parameter '{loc}': {msg}{got}")
    return "; ".join(parts)


def _with_slot_defaults(stage: type[Stage], params: dict[str, Any]) -> dict[str, Any]:
    """A slot's table refines the slot's default sub-stage unless it names another plugin, so
    ``--set model.segmentation.refiner.spatial_window=5`` keeps the default EM and the rest of
    its refiner's settings."""
    out = dict(params)
    for name, (_, default) in slot_tables(stage).items():
        given = out.get(name)
        if default and isinstance(given, dict):
            out[name] = _refined(default, given)
    return out


def _refined(default: dict[str, Any], given: dict[str, Any]) -> dict[str, Any]:
    """``default`` with ``given`` merged in, table by table; a table naming another ``plugin`` than
    the default's is a new variant and replaces it."""
    if given.get("plugin", default.get("plugin")) != default.get("plugin"):
        return given
    out = dict(default)
    for key, value in given.items():
        nested = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = _refined(out[key], value) if nested else value
    return out


def validate_params(stage: type[Stage], params: dict[str, Any], where: str, registry: Registry) -> Params:
    """The stage's parameter model built from ``params``; slots are checked against their kind."""
    try:
        model = stage.Params.model_validate(_with_slot_defaults(stage, params))
    except ValidationError as err:
        raise PipelineError(f"{where} ({stage.key()}): {format_validation(err)}") from None
    for field_name, kind in stage.slots.items():
        slot = getattr(model, field_name)
        if not isinstance(slot, Slot):
            raise PipelineError(f"{where} ({stage.key()}): slot {field_name!r} must be a table with a 'plugin'")
        try:
            sub = registry.get(kind, slot.plugin)
        except RegistryError as exc:
            raise PipelineError(f"{where} slot {field_name!r}: {exc}") from None
        resolved = validate_params(sub, slot.params, f"{where} slot {field_name!r}", registry)
        model = model.model_copy(update={field_name: Slot(plugin=slot.plugin, **resolved.model_dump())})
    return model


def build_pipeline(raw: dict[str, Any], registry: Registry, source: str = "pipeline") -> Pipeline:
    """Validate a raw pipeline dict completely (plugins, parameters, ports, types, cycles)."""
    try:
        spec = PipelineSpec.model_validate(raw)
    except ValidationError as err:
        first = err.errors()[0]
        loc = ".".join(str(x) for x in first["loc"])
        raise PipelineError(f"{source}: '{loc}': {first['msg']}") from None
    if not spec.nodes:
        raise PipelineError(f"{source}: the pipeline has no nodes")
    errors: list[str] = []
    nodes: dict[str, Node] = {}
    for name, ns in spec.nodes.items():
        try:
            stage = registry.get(ns.kind, ns.plugin)
            params = validate_params(stage, ns.params, f"node {name!r}", registry)
        except (RegistryError, PipelineError) as exc:
            errors.append(str(exc) if isinstance(exc, PipelineError) else f"node {name!r}: {exc}")
            continue
        nodes[name] = Node(name, stage, params, {})
    for name, node in nodes.items():
        errors += _wire(node, spec.nodes[name].inputs, nodes, spec)
    if errors:
        raise PipelineError(
            f"{source}: "
            + ("\n  ".join(errors) if len(errors) == 1 else f"{len(errors)} problems:\n  " + "\n  ".join(errors))
        )
    graph = {n: {src for src, _ in node.inputs.values()} for n, node in nodes.items()}
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as exc:
        cycle = " -> ".join(exc.args[1])
        raise PipelineError(f"{source}: the pipeline has a cycle: {cycle}") from None
    return Pipeline(spec.pipeline, nodes, order)


def _wire(node: Node, wiring: dict[str, str], nodes: dict[str, Node], spec: PipelineSpec) -> list[str]:
    errors = []
    stage = node.stage
    for port in wiring:
        if port not in stage.inputs:
            errors.append(
                f"{node.label}: no input port {port!r} (inputs: {', '.join(stage.inputs) or 'none'}); "
                f"drop the wire with --set {node.name}.inputs.{port}="
            )
    for port, want in stage.inputs.items():
        ref = wiring.get(port)
        if ref is None:
            if not want.optional:
                offers = [
                    f"{n}.{out}"
                    for n, other in nodes.items()
                    if n != node.name
                    for out, p in other.stage.outputs.items()
                    if issubclass(p.type, want.type)
                ]
                hint = f"; outputs of that type: {', '.join(offers)}" if offers else ""
                errors.append(
                    f"{node.label}: input {port!r} ({want.type.type_name}) is not connected: wire it with "
                    f"--set {node.name}.inputs.{port}=NODE.PORT{hint}"
                )
            continue
        src_name, dot, src_port = ref.partition(".")
        if not dot or src_name not in spec.nodes:
            errors.append(
                f"{node.label}: input {port!r} = {ref!r} does not name 'node.port' of an existing node "
                f"(nodes: {', '.join(spec.nodes)})"
            )
            continue
        if src_name not in nodes:
            continue  # that node's own error is already reported
        src = nodes[src_name]
        have = src.stage.outputs.get(src_port)
        if have is None:
            errors.append(
                f"{node.label}: input {port!r} = {ref!r}, but {src.label} has no output {src_port!r} "
                f"(outputs: {', '.join(src.stage.outputs)})"
            )
        elif not issubclass(have.type, want.type):
            errors.append(
                f"{node.label}: input {port!r} expects {want.type.type_name}, but {ref!r} gives {have.type.type_name}"
            )
        else:
            node.inputs[port] = (src_name, src_port)
    return errors


#: The shipped pipeline files (``kinehull run visual_hull`` finds ``pipelines/visual_hull.toml``).
PIPELINES = Path(__file__).resolve().parents[2] / "pipelines"


def pipeline_path(text: str | Path) -> Path:
    """A pipeline file path, or the name of a shipped one (``visual_hull``)."""
    p = Path(text)
    if p.exists() or p.suffix == ".toml" and p.parent != Path("."):
        return p
    name = str(text)
    shipped = PIPELINES / (name if name.endswith(".toml") else f"{name}.toml")
    return shipped if shipped.exists() else p


def load_pipeline(
    path: Path,
    registry: Registry,
    overrides: Sequence[str] = (),
    data_dir: Path | None = None,
) -> tuple[Pipeline, list[str]]:
    """Read, override and validate a pipeline file. Returns the pipeline and any warnings."""
    raw = copy.deepcopy(read_pipeline_file(path))
    warnings = []
    if data_dir is not None:
        replace_source(raw, Path(data_dir), registry)
    warnings += apply_overrides(raw, list(overrides), registry.parameter_names, registry.slot_defaults)
    return build_pipeline(raw, registry, str(path)), warnings
