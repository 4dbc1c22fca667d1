"""Typed records of the files STAR writes, and the one validator they all use.

A record is a dataclass whose fields each carry a Kind: what a value must be (an
integer in a range, a rate in [0, 1], a name, a sha256, an object, ...) and whether
the field is required. ``Record.from_dict(obj, where, what, error)`` checks obj
against its fields (first that every required field is there, then each field's kind,
in field order) and raises ``error`` with one message naming the file, the field and
the value; a subclass adds what spans fields in ``_convert``. Keys the record does not
declare are kept in ``extra``, and the document's key order in ``order``, so
``to_dict()`` gives back the same document: a file read and dumped again with the
same indentation is byte-identical (tests/test_records.py checks every shipped file).

The records themselves live beside their files: pool.json in star.pool (PoolMeta,
PartitionRecord, InnerRecord, EvaluationRecord), a network file's ``meta`` in
star.hardware.network_file (NetworkMeta). Dataclasses and this validator, not a schema
library: the checks are few and must keep their exact messages (tests match them), a
record must carry unknown keys and key order through unchanged, and the core package
gains no dependency (pydantic or msgspec would have to be installed wherever the
runtime runs, embedded hosts included).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar


@dataclass(frozen=True)
class Kind:
    """What a field's value must be: `desc` completes "KEY must be ...", `ok` decides."""

    desc: str
    ok: Callable[[Any], bool]


def is_int(v: Any) -> bool:
    """An int, not a bool."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_number(v: Any) -> bool:
    """A finite int or float, not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


COUNT = Kind("an integer >= 0", lambda v: is_int(v) and v >= 0)
INT = Kind("an integer or null", lambda v: v is None or is_int(v))
#: a count that is at least 1 (tasks, bytes), or null; at most 2**63 - 1, which every
#: JSON reader holds exactly
POSITIVE = Kind(
    "an integer in [1, 2**63 - 1] or null",
    lambda v: v is None or (is_int(v) and 1 <= v < 2**63),
)
RATE = Kind("a number in [0, 1] or null", lambda v: v is None or (is_number(v) and 0 <= v <= 1))
NUMBER = Kind("a finite number or null", lambda v: v is None or is_number(v))
STR = Kind("a string", lambda v: isinstance(v, str))
OBJECT = Kind("an object", lambda v: isinstance(v, dict))
LIST = Kind("a list", lambda v: isinstance(v, list))
BOOL = Kind("true or false", lambda v: isinstance(v, bool))
OBJECT_OR_NULL = Kind("an object or null", lambda v: v is None or isinstance(v, dict))
STR_OR_NULL = Kind("a string or null", lambda v: v is None or isinstance(v, str))
STRINGS = Kind(
    "a list of strings", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v)
)
INTS_OR_NULL = Kind(
    "a list of integers or null",
    lambda v: v is None or (isinstance(v, list) and all(map(is_int, v))),
)
NUMBERS = Kind("a list of finite numbers", lambda v: isinstance(v, list) and all(map(is_number, v)))
ANY = Kind("anything", lambda v: True)


def shown(v: Any, limit: int = 60) -> str:
    """repr(v) for an error line: at most `limit` characters (a huge integer or a deep
    nest is cut, "..." marking the cut)."""
    if is_int(v) and v.bit_length() > 200:  # repr of a 4,300-digit int would raise
        return f"an integer of {v.bit_length()} bits"
    text = repr(v)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def int_in(lo: int, hi: int) -> Kind:
    """An integer (not a bool) in [lo, hi]."""
    return Kind(f"an integer in [{lo}, {hi}]", lambda v: is_int(v) and lo <= v <= hi)


def one_of(*values: Any) -> Kind:
    """One of the given values."""
    return Kind(" or ".join(repr(v) for v in values), lambda v: v in values)


def matching(pattern: str, desc: str) -> Kind:
    """A string that matches `pattern` in full."""
    rx = re.compile(pattern)
    return Kind(desc, lambda v: isinstance(v, str) and rx.fullmatch(v) is not None)


SHA256 = matching("[0-9a-f]{64}", "a sha256 (64 lowercase hex digits)")


def spec(kind: Kind, *, required: bool = False) -> Any:
    """A record field of this kind (None while absent from the document)."""
    return field(default=None, metadata={"kind": kind, "required": required})


R = TypeVar("R", bound="Record")


@dataclass(kw_only=True)
class Record:
    """Base of the typed records (see the module docstring)."""

    extra: dict[str, Any] = field(default_factory=dict, repr=False)
    order: tuple[str, ...] = field(default=(), repr=False, compare=False)

    @classmethod
    def specs(cls) -> Iterator[tuple[str, Kind, bool]]:
        """(name, kind, required) of each declared field, in declaration order."""
        for f in fields(cls):
            if "kind" in f.metadata:
                yield f.name, f.metadata["kind"], f.metadata["required"]

    @classmethod
    def check(
        cls, obj: Any, where: str, what: str = "", error: type[Exception] = ValueError
    ) -> None:
        """Raise `error` unless obj is an object whose fields have their kinds."""
        if not isinstance(obj, dict):
            for_what = f" for {what.strip()}" if what else ""
            raise error(f"{where}: expected an object{for_what}, got {type(obj).__name__}")
        for name, _, required in cls.specs():
            if required and name not in obj:
                raise error(f"{where} lacks the field {what}{name!r}")
        for name, kind, _ in cls.specs():
            if name in obj and not kind.ok(obj[name]):
                raise error(f"{where}: {what}{name} must be {kind.desc}, got {shown(obj[name])}")

    @classmethod
    def from_dict(
        cls: type[R], obj: Any, where: str, what: str = "", error: type[Exception] = ValueError
    ) -> R:
        """The record of a document `obj` (from `where`, a file), checked: `error` names
        the first thing wrong, prefixed by `what` (say "partition 3's ")."""
        cls.check(obj, where, what, error)
        names = {name for name, _, _ in cls.specs()}
        values = {k: v for k, v in obj.items() if k in names}
        values = cls._convert(values, where, what, error)
        extra = {k: v for k, v in obj.items() if k not in names}
        return cls(**values, extra=extra, order=tuple(obj))

    @classmethod
    def _convert(
        cls, values: dict[str, Any], where: str, what: str, error: type[Exception]
    ) -> dict[str, Any]:
        """Checks across fields, and nested records built; values is the declared fields."""
        return values

    def to_dict(self) -> dict[str, Any]:
        """The document: keys in the order read (new fields, then extras, after them);
        a field still None that the document did not hold is left out."""
        values = {name: getattr(self, name) for name, _, _ in self.specs()}
        out: dict[str, Any] = {}
        for k in self.order:
            if k in values:
                out[k] = dump(values[k])
            elif k in self.extra:
                out[k] = self.extra[k]
        for k, v in values.items():
            if k not in out and v is not None:
                out[k] = dump(v)
        for k, v in self.extra.items():
            out.setdefault(k, v)
        return out


def plain(v: Any) -> Any:
    """v as a JSON writer stores it (star.files.atomic_write_json): tuples as lists, NaN
    and infinite floats as null; check a document about to be written in this form."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    return v


def dump(v: Any) -> Any:
    """v as plain JSON values: records through to_dict, containers element by element."""
    if isinstance(v, Record):
        return v.to_dict()
    if isinstance(v, dict):
        return {k: dump(x) for k, x in v.items()}
    if isinstance(v, list):
        return [dump(x) for x in v]
    return v


__all__ = [
    "ANY",
    "BOOL",
    "COUNT",
    "INT",
    "INTS_OR_NULL",
    "LIST",
    "NUMBER",
    "NUMBERS",
    "OBJECT",
    "OBJECT_OR_NULL",
    "POSITIVE",
    "RATE",
    "SHA256",
    "STR",
    "STRINGS",
    "STR_OR_NULL",
    "Kind",
    "Record",
    "dump",
    "int_in",
    "is_int",
    "is_number",
    "matching",
    "one_of",
    "plain",
    "spec",
]
