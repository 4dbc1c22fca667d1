"""One network on disk: a NumPy .npz without pickle.

Arrays ``W0, b0, W1, b1, ...`` hold layer l's weights (out, in) and biases
(out,): float32 for an fp32 network, int16 for an int16 one. The array
``meta`` is a 0-d unicode string holding a JSON object::

    {"format": "star-network", "version": 1, "precision": "fp32" | "int16",
     "layers": L, "layer_sizes": [in, ..., out], "activation": "tanh",
     "output_activation": "linear",
     # int16 only (docs/fixed_point.md):
     "input_frac": fi, "output_frac": fo, "weight_frac": [...], "bias_frac": [...],
     "hidden_in_frac": 12, "hidden_frac": 15, "rounding": "half_up",
     "tanh": "poly16x4-q3.12-q0.15",
     "user": {...}}          # free-form metadata (source, training run, calibration, ...)

Files are read through star.files.read_input (a regular file of at most 64 MiB: a
FIFO or a device is refused at once) with ``allow_pickle=False``, and checked
completely: a truncated
or corrupted file, a missing or extra array, a wrong dtype or shape, or
metadata that disagrees with the arrays raises NetworkFileError (a
ValueError) naming the file and the problem. A weight-pool partition file
(star.pool: float32 W0..b4, no ``meta``) loads as an fp32 network.

Writes go to a temporary file in the target folder, then os.replace, so a
reader never sees half a file.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from star.files import atomic_write_bytes, read_input
from star.hardware.quantize import (
    HIDDEN_FRAC,
    TANH_IN_FRAC,
    FloatNetwork,
    QuantizedNetwork,
    as_float_layers,
)
from star.layers import layers_npz, npz_arrays
from star.records import ANY, OBJECT, Record, one_of, spec

FORMAT = "star-network"
VERSION = 1
TANH_ID = "poly16x4-q3.12-q0.15"

_ARRAY_NAME = re.compile(r"^(W|b)(0|[1-9][0-9]*)$")


class NetworkFileError(ValueError):
    """A network file is missing, truncated, corrupted or inconsistent."""


def _as_network(net: Any) -> FloatNetwork | QuantizedNetwork:
    if isinstance(net, (FloatNetwork, QuantizedNetwork)):
        return net
    if getattr(net, "precision", None) == "int16" and hasattr(net, "weight_frac"):
        # star._core.Int16Network
        return QuantizedNetwork(
            layers=tuple(net.layers()),
            weight_frac=tuple(net.weight_frac),
            bias_frac=tuple(net.bias_frac),
            input_frac=int(net.input_frac),
            output_frac=int(net.output_frac),
        )
    return FloatNetwork(layers=tuple(as_float_layers(net)))


def network_bytes(net: Any, meta: dict[str, Any] | None = None) -> bytes:
    """The .npz file contents for a network (see the module docstring)."""
    n = _as_network(net)
    dtype = np.float32 if n.precision == "fp32" else np.int16
    layers = [
        (np.ascontiguousarray(W, dtype=dtype), np.ascontiguousarray(b, dtype=dtype))
        for W, b in n.layers
    ]
    user = dict(n.meta)
    if meta:
        user.update(meta)
    info = NetworkMeta(
        format=FORMAT,
        version=VERSION,
        precision=n.precision,
        layers=len(n.layers),
        layer_sizes=n.layer_sizes,
        activation="tanh",
        output_activation="linear",
        user=user,
    )
    if isinstance(n, QuantizedNetwork):
        info.input_frac = int(n.input_frac)
        info.output_frac = int(n.output_frac)
        info.weight_frac = [int(v) for v in n.weight_frac]
        info.bias_frac = [int(v) for v in n.bias_frac]
        info.hidden_in_frac, info.hidden_frac = TANH_IN_FRAC, HIDDEN_FRAC
        info.rounding, info.tanh = "half_up", TANH_ID
    meta_arr = dump_meta(info)
    return layers_npz(layers, {"meta": meta_arr})


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"metadata value of type {type(o).__name__} is not JSON serialisable")


def save_network(path: str | os.PathLike, net: Any, meta: dict[str, Any] | None = None) -> Path:
    """Write a network (QuantizedNetwork, FloatNetwork, star._core network or
    a list of float (W, b) pairs) to path atomically; meta is merged into "user"."""
    return atomic_write_bytes(path, network_bytes(net, meta))


def load_network(path: str | os.PathLike) -> FloatNetwork | QuantizedNetwork:
    """Read and validate a network file (FloatNetwork for fp32, QuantizedNetwork for int16)."""
    path = Path(path)
    try:
        data = read_input(path, "network file", error=NetworkFileError)
    except FileNotFoundError as exc:
        raise NetworkFileError(str(exc)) from None
    except OSError as exc:
        raise NetworkFileError(f"network file {path} cannot be read: {exc}") from None
    try:
        arrays = npz_arrays(data)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, zlib.error) as exc:
        raise NetworkFileError(
            f"network file {path} is truncated or corrupted (not a readable .npz: {exc})"
        ) from None
    try:
        return _parse(arrays)
    except NetworkFileError as exc:
        raise NetworkFileError(f"network file {path}: {exc}") from None


_PRECISIONS = ("fp32", "int16")
# the fixed-point arithmetic an int16 file must have been made for (docs/fixed_point.md)
_INT16_ARITHMETIC = (
    ("hidden_in_frac", TANH_IN_FRAC),
    ("hidden_frac", HIDDEN_FRAC),
    ("rounding", "half_up"),
    ("tanh", TANH_ID),
)


@dataclass(kw_only=True)
class NetworkMeta(Record):
    """A network file's ``meta`` (the module docstring): the format, the layers' shape and
    arithmetic, and the free-form ``user`` object. The fields that must agree with the
    arrays (layers, layer_sizes) and the int16 ones are checked by ``check_arrays`` and
    ``int16_formats``, which know the arrays."""

    format: str = spec(one_of(FORMAT), required=True)
    version: int = spec(one_of(VERSION), required=True)
    precision: str = spec(one_of(*_PRECISIONS), required=True)
    layers: int | None = spec(ANY)
    layer_sizes: list[int] | None = spec(ANY)
    activation: str | None = spec(ANY)
    output_activation: str | None = spec(ANY)
    input_frac: int | None = spec(ANY)
    output_frac: int | None = spec(ANY)
    weight_frac: list[int] | None = spec(ANY)
    bias_frac: list[int] | None = spec(ANY)
    hidden_in_frac: int | None = spec(ANY)
    hidden_frac: int | None = spec(ANY)
    rounding: str | None = spec(ANY)
    tanh: str | None = spec(ANY)
    user: dict[str, Any] | None = spec(OBJECT)

    @classmethod
    def check(
        cls, obj: Any, where: str, what: str = "", error: type[Exception] = NetworkFileError
    ) -> None:
        if not isinstance(obj, dict):
            raise error("'meta' must be a JSON object")
        if obj.get("format") != FORMAT:
            raise error(f"'meta' format is {obj.get('format')!r}, expected {FORMAT!r}")
        if obj.get("version") != VERSION:
            raise error(
                f"format version {obj.get('version')!r} is not supported "
                f"(this STAR reads {VERSION})"
            )
        if obj.get("precision") not in _PRECISIONS:
            raise error(f"precision must be 'fp32' or 'int16', got {obj.get('precision')!r}")
        super().check(obj, where, what, error)

    def int16_formats(self, n_layers: int) -> tuple[list[int], list[int], int, int]:
        """(weight_frac, bias_frac, input_frac, output_frac) of an int16 network, checked:
        the file must have been made for this STAR's fixed-point arithmetic."""
        for key, expect in _INT16_ARITHMETIC:
            if getattr(self, key) != expect:
                raise NetworkFileError(
                    f"meta {key!r} is {getattr(self, key)!r}; this STAR implements {expect!r} "
                    "(the file was made for different fixed-point arithmetic: quantise its "
                    "float network again, star.hardware.quantize.quantize, to run it here)"
                )
        try:
            wf = [int(v) for v in self.weight_frac]  # type: ignore[union-attr]
            bf = [int(v) for v in self.bias_frac]  # type: ignore[union-attr]
            fi = int(self.input_frac)  # type: ignore[arg-type]
            fo = int(self.output_frac)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise NetworkFileError(f"int16 metadata incomplete or malformed ({exc!r})") from None
        if len(wf) != n_layers or len(bf) != n_layers:
            raise NetworkFileError("weight_frac and bias_frac need one entry per layer")
        return wf, bf, fi, fo


def load_meta(arrays: dict[str, np.ndarray]) -> NetworkMeta | None:
    """The NetworkMeta of a file's arrays (popping ``meta``), checked; None without one
    (a weight-pool partition file)."""
    if "meta" not in arrays:
        return None
    m = arrays.pop("meta")
    if m.dtype.kind != "U" or m.ndim != 0:
        raise NetworkFileError("'meta' must be a 0-d string array holding JSON")
    try:
        obj = json.loads(str(m))
    except (ValueError, RecursionError) as exc:  # ValueError: JSON, a 4,300-digit int
        what = "nested too deeply" if isinstance(exc, RecursionError) else exc
        raise NetworkFileError(f"'meta' is not valid JSON ({what})") from None
    return NetworkMeta.from_dict(obj, "meta", error=NetworkFileError)


def dump_meta(meta: NetworkMeta) -> np.ndarray:
    """The ``meta`` array of a file: meta as JSON with sorted keys."""
    return np.array(json.dumps(meta.to_dict(), sort_keys=True, default=_json_default))


def _layer_arrays(
    arrays: dict[str, np.ndarray], precision: str
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (W, b) pairs of the arrays W0, b0, ..., checked: names, pairs, dtypes, shapes
    that chain, finite fp32 weights."""
    for k in arrays:
        if not _ARRAY_NAME.match(k):
            raise NetworkFileError(
                f"unexpected array {k!r} (expected W0, b0, W1, b1, ... and meta)"
            )
    n_layers = len([k for k in arrays if k.startswith("W")])
    if n_layers == 0:
        raise NetworkFileError("no layers (no W0 array)")
    for li in range(n_layers):
        for name in (f"W{li}", f"b{li}"):
            if name not in arrays:
                raise NetworkFileError(f"array {name!r} is missing")
    if len(arrays) != 2 * n_layers:
        raise NetworkFileError("the W and b arrays do not pair up (W0, b0, ..., W{L-1}, b{L-1})")
    want = np.dtype(np.float32) if precision == "fp32" else np.dtype(np.int16)
    layers: list[tuple[np.ndarray, np.ndarray]] = []
    prev = None
    for li in range(n_layers):
        W, b = arrays[f"W{li}"], arrays[f"b{li}"]
        for name, a in ((f"W{li}", W), (f"b{li}", b)):
            if a.dtype != want:
                raise NetworkFileError(
                    f"array {name!r} has dtype {a.dtype}, expected {want} ({precision})"
                )
        if W.ndim != 2 or b.shape != (W.shape[0],):
            raise NetworkFileError(
                f"layer {li}: W{li} {W.shape} and b{li} {b.shape} do not form a layer"
            )
        if W.size == 0:
            raise NetworkFileError(f"layer {li} is empty")
        if prev is not None and W.shape[1] != prev:
            raise NetworkFileError(
                f"layer {li}: in={W.shape[1]} does not match the previous out={prev}"
            )
        prev = W.shape[0]
        if precision == "fp32" and not (np.isfinite(W).all() and np.isfinite(b).all()):
            raise NetworkFileError(f"layer {li} has NaN or infinite weights")
        layers.append((W, b))
    return layers


def _parse(arrays: dict[str, np.ndarray]) -> FloatNetwork | QuantizedNetwork:
    meta = load_meta(arrays)
    n_layers = len([k for k in arrays if k.startswith("W")])
    if meta is not None and meta.layers != n_layers:
        raise NetworkFileError(
            f"meta says {meta.layers} layers but the file holds {n_layers} weight arrays"
        )
    precision = "fp32" if meta is None else meta.precision
    layers = _layer_arrays(arrays, precision)
    sizes = [int(layers[0][0].shape[1])] + [int(W.shape[0]) for W, _ in layers]
    if meta is not None and meta.layer_sizes != sizes:
        raise NetworkFileError(f"meta layer_sizes {meta.layer_sizes} != arrays' {sizes}")
    user = dict(meta.user or {}) if meta is not None else {}
    if meta is None or precision == "fp32":
        return FloatNetwork(layers=tuple(layers), meta=user)
    wf, bf, fi, fo = meta.int16_formats(n_layers)
    net = QuantizedNetwork(
        layers=tuple(layers),
        weight_frac=tuple(wf),
        bias_frac=tuple(bf),
        input_frac=fi,
        output_frac=fo,
        meta=user,
    )
    try:
        net.to_core()  # the C++ core checks formats and weight ranges, naming the layer
    except ValueError as exc:
        raise NetworkFileError(str(exc)) from None
    return net
