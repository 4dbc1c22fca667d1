"""Hardware spec files and the emulated accelerator (a thin layer over star._core).

A spec file (models/hardware/<name>.json) is JSON::

    {"format": "star-hardware-spec", "version": 1, "name": ..., "description": ...,
     "spec":    {<field>: <value>, ...},     # every field of star._core.HardwareSpec
     "sources": {<field>: "<where the value comes from>", ...}}   # one per field

This module checks the file's structure and that every spec field has a
source; the fields themselves (unknown, missing, repeated names, types and
value domains) are checked by the C++ core (cpp/include/star/hardware_spec.hpp),
whose ValueError names the field. Units: bytes, bits, ns, pJ, mW.

    >>> from star.hardware.accelerator import load_spec, make_accelerator, list_specs
    >>> list_specs()
    ['star-16kb-macro', 'star-paper']
    >>> acc = make_accelerator("star-paper")
    >>> y, report = acc.infer(net, x)      # net: star._core.Int16Network / Fp32Network
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from star import _core

SPEC_FORMAT = "star-hardware-spec"
SPEC_VERSION = 1
_TOP_KEYS = {"format", "version", "name", "description", "spec", "sources"}


class SpecError(ValueError):
    """A hardware spec file is missing, malformed or incomplete."""


def specs_dir() -> Path:
    """Folder of the shipped spec files (models/hardware)."""
    from star.paths import models_dir

    return models_dir() / "hardware"


def list_specs() -> list[str]:
    """Names of the shipped specs (usable with load_spec)."""
    return sorted(p.stem for p in specs_dir().glob("*.json"))


def spec_path(name_or_path: str | os.PathLike) -> Path:
    """A shipped spec's file by name, or the given path if it names a file."""
    p = Path(name_or_path)
    if p.suffix == ".json" or p.is_file() or os.sep in str(name_or_path):
        if not p.is_file():
            raise SpecError(f"hardware spec file {p} not found")
        return p
    candidate = specs_dir() / f"{name_or_path}.json"
    if not candidate.is_file():
        raise SpecError(
            f"unknown hardware spec {str(name_or_path)!r}; shipped specs: "
            f"{', '.join(list_specs())} (or give the path of a .json spec file)"
        )
    return candidate


@dataclass(frozen=True)
class SpecFile:
    """A parsed spec file: the C++ spec plus its description and per-field sources."""

    path: Path
    name: str
    description: str
    spec: Any  # star._core.HardwareSpec
    sources: dict[str, str]

    def fields(self) -> dict[str, Any]:
        return self.spec.to_dict()


def read_spec_file(name_or_path: str | os.PathLike) -> SpecFile:
    """Parse and validate a spec file (see the module docstring)."""
    from star.files import read_input

    path = spec_path(name_or_path)
    try:
        doc = json.loads(read_input(path, "spec file", 1 << 20, error=SpecError))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise SpecError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise SpecError(f"{path}: a spec file holds one JSON object")
    missing = sorted(_TOP_KEYS - doc.keys())
    extra = sorted(doc.keys() - _TOP_KEYS)
    if missing:
        raise SpecError(f"{path}: missing top-level key(s) {missing}")
    if extra:
        raise SpecError(f"{path}: unknown top-level key(s) {extra} (allowed: {sorted(_TOP_KEYS)})")
    if doc["format"] != SPEC_FORMAT or doc["version"] != SPEC_VERSION:
        raise SpecError(
            f"{path}: format {doc['format']!r} version {doc['version']!r}; this STAR reads "
            f"{SPEC_FORMAT!r} version {SPEC_VERSION}"
        )
    name = doc["name"]
    if not isinstance(name, str) or not name:
        raise SpecError(f"{path}: 'name' must be a non-empty string")
    if not isinstance(doc["description"], str):
        raise SpecError(f"{path}: 'description' must be a string")
    fields, sources = doc["spec"], doc["sources"]
    if not isinstance(fields, dict) or not isinstance(sources, dict):
        raise SpecError(f"{path}: 'spec' and 'sources' must be JSON objects")
    try:
        spec = _core.HardwareSpec(fields, name)  # unknown / missing fields, types, domains
    except ValueError as exc:
        raise SpecError(f"{path}: {exc}") from None
    for key in _core.HardwareSpec.field_names():
        src = sources.get(key)
        if not isinstance(src, str) or not src.strip():
            raise SpecError(f"{path}: field {key!r} has no source (add a 'sources' entry)")
    stray = sorted(sources.keys() - set(_core.HardwareSpec.field_names()))
    if stray:
        raise SpecError(f"{path}: 'sources' names unknown field(s) {stray}")
    return SpecFile(
        path=path, name=name, description=doc["description"], spec=spec, sources=sources
    )


def load_spec(name_or_path: str | os.PathLike = "star-paper") -> Any:
    """A star._core.HardwareSpec from a shipped spec name or a spec file path."""
    return read_spec_file(name_or_path).spec


def spec_from_fields(fields: dict[str, Any], name: str = "custom") -> Any:
    """A star._core.HardwareSpec from a dict of every field (validated by the C++ core)."""
    return _core.HardwareSpec(dict(fields), name)


def with_fields(spec: Any, **fields: Any) -> Any:
    """A copy of a star._core.HardwareSpec with some fields changed (checked by the core).

    spec: a HardwareSpec, a shipped spec name or a spec file path. The copy keeps
    the spec's name unless ``name=`` is given.
    """
    if not isinstance(spec, _core.HardwareSpec):
        spec = load_spec(spec)
    name = str(fields.pop("name", spec.name))
    return spec_from_fields({**spec.to_dict(), **fields}, name)


def make_accelerator(spec: Any = "star-paper", **fields: Any) -> Any:
    """A fresh star._core.Accelerator (nothing resident, counters zero).

    spec: a shipped spec name, a spec file path, or a star._core.HardwareSpec;
    keyword arguments override fields of it (see :func:`with_fields`), e.g.
    ``make_accelerator("star-paper", sram_bytes=1 << 20)``.
    """
    if fields or not isinstance(spec, _core.HardwareSpec):
        spec = with_fields(spec, **fields)
    return _core.Accelerator(spec)


def core_network(net: Any, tag: str = "") -> Any:
    """star._core network for a QuantizedNetwork / FloatNetwork / core network / (W, b) list.

    Convert once and keep the object: residency is keyed by the core network's id.
    """
    if isinstance(net, (_core.Int16Network, _core.Fp32Network)):
        return net
    if hasattr(net, "to_core"):
        return net.to_core(tag)
    from star.hardware.quantize import as_float_layers

    return _core.Fp32Network(as_float_layers(net), tag)


def report_summary(acc: Any) -> dict[str, Any]:
    """The accelerator's accumulated counters with the spec that produced them."""
    d = acc.counters.to_dict()
    d["spec"] = acc.spec.name
    return d
