"""The artifact contract: typed data that flows between stages and records itself."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

from kinehull.artifacts.codec import Record, encode

if TYPE_CHECKING:
    import rerun as rr

ARTIFACT_TYPES: dict[str, type[Artifact]] = {}


class Artifact:
    """Base of every artifact type.

    A subclass names itself (``type_name``), encodes to one or more records (``to_records``), is
    rebuilt bit for bit from them (``from_records``), says what it holds in one line (``summary``)
    and draws itself into a rerun recording (``log_rerun``). Subclasses register on definition, so
    a recording can be decoded once the plugins that define its types are loaded.
    """

    type_name: ClassVar[str]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        name = cls.__dict__.get("type_name")
        if name:
            if name in ARTIFACT_TYPES and ARTIFACT_TYPES[name] is not cls:
                raise TypeError(f"artifact type name {name!r} is taken by {ARTIFACT_TYPES[name].__qualname__}")
            ARTIFACT_TYPES[name] = cls

    def to_records(self) -> Iterator[Record]:
        raise NotImplementedError

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> Artifact:
        raise NotImplementedError

    def summary(self) -> str:
        return self.type_name

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        """Log into ``rec`` under entity ``path``; the default logs nothing."""

    def check(self) -> list[str]:
        """What looks implausible in this result (an empty hull, a frame without points); each
        line becomes a warning in the producing node's record. The default finds nothing."""
        return []

    def prepare(self, map_fn: Any) -> None:
        """Materialise lazy content inside the producing stage's timing (default: nothing).

        map_fn: the run's executor ``map(fn, items)`` for parallel loading.
        """

    def same_as(self, other: Artifact) -> bool:
        """Bit-for-bit equality of the encoded records (NaN equals NaN, -0.0 differs from 0.0)."""
        if type(self) is not type(other):
            return False
        mine, theirs = list(self.to_records()), list(other.to_records())
        return len(mine) == len(theirs) and all(encode(*m) == encode(*t) for m, t in zip(mine, theirs))


def artifact_type(name: str) -> type[Artifact]:
    """The registered artifact class called ``name``."""
    try:
        return ARTIFACT_TYPES[name]
    except KeyError:
        known = ", ".join(sorted(ARTIFACT_TYPES))
        raise KeyError(f"unknown artifact type {name!r} (known: {known})") from None
