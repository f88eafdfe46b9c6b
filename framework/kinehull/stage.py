"""Stage variants: a kind, a name, typed ports, a pydantic parameter model and a ``run`` method."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict

from kinehull.artifacts import Artifact

T = TypeVar("T")
R = TypeVar("R")


def type_name(annotation: object) -> str:
    """``int``, ``one of 'a', 'b'`` (a Literal), ``float | None``: a parameter's type, readable."""
    if getattr(annotation, "__origin__", None) is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(annotation))
    return getattr(annotation, "__name__", None) or str(annotation).replace("typing.", "")


class Params(BaseModel):
    """Base of every stage's parameters: unknown fields are errors, values are validated on
    assignment, and NaN or infinity is never a valid number."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=True, allow_inf_nan=False)


class NoParams(Params):
    """A stage without parameters."""


_ParamsBase = Params  # inside Stage, ``Params`` names the variant's own model


class Slot(BaseModel):
    """A sub-stage chosen in a composite stage's parameters: ``{plugin = "name", <its params>...}``."""

    model_config = ConfigDict(extra="allow", frozen=True)
    plugin: str

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})

    def with_params(self, **params: Any) -> Slot:
        """The same sub-stage with ``params`` set over its own (a composite deciding some of them:
        a part's rows, a reference frame, the joint's name)."""
        return Slot(plugin=self.plugin, **{**self.params, **params})


@dataclass(frozen=True)
class Port:
    """A typed stage input or output. ``optional`` inputs may be left unwired or receive None."""

    type: type[Artifact]
    doc: str = ""
    optional: bool = False


class StageError(RuntimeError):
    """A stage failed in a way it can explain (bad input data, no convergence...)."""


class Context:
    """What a running stage may use: its node name, executor, progress, files and iteration log."""

    def __init__(
        self,
        node: str,
        artifact_dir: Path,
        map_fn: Callable[[Callable[[Any], Any], Sequence[Any]], list[Any]],
        progress_fn: Callable[[str, str, int, int], None],
        iteration_fn: Callable[[str, int, dict[str, Artifact | None]], None],
        make_stage: Callable[[str, Slot], Stage],
        seed: int = 0,
        wiring: dict[str, str] | None = None,
    ) -> None:
        self.node = node
        #: each wired input port's source, ``node.port``: also the entity of its drawing in run.rrd
        self.wiring = dict(wiring or {})
        self.artifact_dir = artifact_dir
        self._map = map_fn
        self._progress = progress_fn
        self._iteration = iteration_fn
        self._make_stage = make_stage
        self.seed = seed
        self.warnings: list[str] = []
        self._scopes: list[str] = []
        self._held: list[tuple[list[str], int]] = []  # each hold's list, and the scopes open when it began
        self._iteration_next: dict[str, int] = {}  # per port, the first iteration number not yet recorded
        self._iteration_shift: dict[str, int] = {}  # per port, what the current series' numbers are moved by

    def warn(self, message: str) -> None:
        """Report a degradation the run goes on with (shown, and kept in the node's record),
        prefixed by the open ``scope`` labels; inside ``held_warnings``, collected there instead."""
        if self._held:
            held, depth = self._held[-1]
            held.append(": ".join([*self._scopes[depth:], message]))  # its own scopes: warned again in the outer ones
            return
        message = ": ".join([*self._scopes, message])
        self.warnings.append(message)
        print(f"  [{self.node}] warning: {message}", file=sys.stderr)

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str = "") -> list[R]:
        """``[fn(x) for x in items]`` through the run's executor (``fn`` picklable for process pools)."""
        items = list(items)
        self.progress(desc, 0, len(items))
        out = self._map(fn, items)
        self.progress(desc, len(items), len(items))
        return out

    def progress(self, desc: str, done: int, total: int) -> None:
        """Report progress of a long loop (shown on the terminal)."""
        self._progress(self.node, desc, done, total)

    def track(self, items: Iterable[T], total: int, desc: str = "") -> Iterable[T]:
        """Iterate ``items`` reporting progress after each one."""
        self.progress(desc, 0, total)
        for i, item in enumerate(items, 1):
            yield item
            self.progress(desc, i, total)

    def record_iteration(self, iteration: int, outputs: dict[str, Artifact | None]) -> None:
        """Record a composite stage's intermediate outputs for one iteration (None ports are left
        out): written to ``run.mcap`` and drawn in ``run.rrd`` while the stage goes on, not
        after the node. A series that starts again is numbered on (``_numbered``)."""
        for port, art in outputs.items():
            if art is not None and not isinstance(art, Artifact):
                raise TypeError(f"iteration {iteration}: output {port!r} is {type(art).__name__}, not an Artifact")
        self._iteration(self.node, self._numbered(iteration, [p for p, a in outputs.items() if a is not None]), outputs)

    def _numbered(self, iteration: int, ports: list[str]) -> int:
        """The number an iteration is recorded under: the stage's own, unless one of ``ports`` already
        holds it (a composite running an iterating sub-stage again, the body model's EM once per
        exercise, whose iterations would otherwise be merged with the last run's): then that series
        is numbered on after the last recorded one, in order."""
        shift = max((self._iteration_shift.get(p, 0) for p in ports), default=0)
        used = max((self._iteration_next.get(p, 0) for p in ports), default=0)
        if iteration + shift < used:
            shift = used - iteration
        for port in ports:
            self._iteration_shift[port] = shift
            self._iteration_next[port] = iteration + shift + 1
        return iteration + shift

    @contextmanager
    def scope(self, label: str) -> Iterator[None]:
        """Warnings given inside (by this stage or its sub-stages) start with ``label``: a composite
        that runs one sub-stage per item (an exercise, a part) names the item its sub-stage warns about."""
        self._scopes.append(label)
        try:
            yield
        finally:
            self._scopes.pop()

    @contextmanager
    def held_warnings(self) -> Iterator[list[str]]:
        """Warnings given inside (by this stage or its sub-stages) are collected in the list it
        yields, neither shown nor kept: a composite that runs a sub-stage again and again (the EM's
        aligner, every iteration) ``warn``s again only those about the result it keeps. If the block
        raises, they are given as warnings before the error goes on."""
        held: list[str] = []
        self._held.append((held, len(self._scopes)))
        try:
            yield held
        except BaseException:
            self._held.pop()
            for message in held:  # what led up to a failure is shown after all
                self.warn(message)
            raise
        self._held.pop()

    def make_stage(self, kind: str, slot: Slot) -> Stage:
        """Instantiate a sub-stage chosen in a slot (already validated at load time)."""
        return self._make_stage(kind, slot)

    def run_stage(self, stage: Stage, **inputs: Artifact | None) -> dict[str, Artifact | None]:
        """Run a sub-stage (from ``make_stage``) in this node's context and return its outputs,
        checked as a node's are: raises TypeError naming the sub-stage and the port at fault."""
        where = f"sub-stage {stage.key()}: "
        unknown = sorted(set(inputs) - set(stage.inputs))
        if unknown:
            raise TypeError(f"{where}no input port {unknown[0]!r} (inputs: {', '.join(stage.inputs) or 'none'})")
        for port in stage.missing_inputs(inputs):
            raise TypeError(f"{where}input {port!r} is required, but was not given or is None")
        outputs = stage.run(self, **inputs)
        stage.check_outputs(outputs, where)
        return outputs

    def rng(self, salt: int = 0) -> np.random.Generator:
        """A generator seeded from the run's seed, the node name and ``salt``."""
        return np.random.default_rng([self.seed, salt, *self.node.encode()])


class Stage:
    """Base class of a stage variant.

    Subclasses set ``kind`` (a registered kind: ``hookspec.kinehull_register_kinds``), ``name``
    (the variant, e.g. ``dominant-motion``), ``inputs`` / ``outputs`` (port name to ``Port``),
    ``Params`` (a ``Params`` subclass), and ``slots`` (parameter field name to the kind of
    sub-stage it selects, for composite stages); a source may name ``disk_variant``, the source
    variant that reads what it yields from a folder (``--data``; default ``easymocap``); then implement
    ``run(ctx, **inputs) -> {output port: artifact}``.
    """

    kind: ClassVar[str]
    name: ClassVar[str]
    inputs: ClassVar[dict[str, Port]] = {}
    outputs: ClassVar[dict[str, Port]] = {}
    Params: ClassVar[type[Params]] = NoParams
    slots: ClassVar[dict[str, str]] = {}
    disk_variant: ClassVar[str | None] = None

    def __init__(self, params: _ParamsBase) -> None:
        self.params = params

    @classmethod
    def key(cls) -> str:
        return f"{cls.kind}/{cls.name}"

    @classmethod
    def describe(cls) -> str:
        """First line of the docstring."""
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""

    @classmethod
    def missing_inputs(cls, inputs: dict[str, Any]) -> list[str]:
        """The required input ports that ``inputs`` leaves out or gives as None, in declared order."""
        return [port for port, want in cls.inputs.items() if inputs.get(port) is None and not want.optional]

    @classmethod
    def check_outputs(cls, outputs: Any, where: str = "") -> None:
        """Raise TypeError unless ``outputs`` (what ``run`` returned) is a dict of exactly the
        declared ports, each of its declared type, None only where optional; ``where`` starts
        the message (names a sub-stage)."""
        if not isinstance(outputs, dict):
            raise TypeError(f"{where}run() returned {type(outputs).__name__}, expected a dict of outputs")
        declared = cls.outputs
        if set(outputs) != set(declared):
            raise TypeError(f"{where}run() returned outputs {sorted(outputs)}, the stage declares {sorted(declared)}")
        for port, art in outputs.items():
            want = declared[port]
            if art is None and not want.optional:
                raise TypeError(f"{where}output {port!r} is None but is not optional")
            if art is not None and not isinstance(art, want.type):
                raise TypeError(f"{where}output {port!r} is {type(art).__name__}, declared {want.type.type_name}")

    def run(self, ctx: Context, **inputs: Any) -> dict[str, Artifact | None]:
        raise NotImplementedError
