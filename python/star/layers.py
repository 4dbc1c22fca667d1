"""A network's weights as plain arrays, and the one .npz form every file uses.

`Layers` is [(W (out, in), b (out,))] per layer, input layer first. Pool partitions,
search records and network files (star.hardware.network_file) all store layer li as the
arrays "W<li>" and "b<li>" of an uncompressed .npz; a network file adds its
metadata as one more array.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np

Layers = list[tuple[np.ndarray, np.ndarray]]


def layers_npz(
    layers: Sequence[tuple[np.ndarray, np.ndarray]], extra: Mapping[str, np.ndarray] | None = None
) -> bytes:
    """The .npz bytes of `layers` (arrays W0, b0, W1, ...), then `extra`'s arrays."""
    arrays: dict[str, np.ndarray] = {}
    for li, (W, b) in enumerate(layers):
        arrays[f"W{li}"] = np.asarray(W)
        arrays[f"b{li}"] = np.asarray(b)
    arrays.update(extra or {})
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as bool
    return buf.getvalue()


def npz_arrays(data: bytes) -> dict[str, np.ndarray]:
    """Every array of .npz bytes (no pickles). Raises what np.load raises on bad data."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def npz_layers(data: bytes, n_layers: int) -> Layers:
    """The first n_layers (W, b) pairs of .npz bytes; KeyError if one is missing."""
    arrays = npz_arrays(data)
    return [(arrays[f"W{li}"], arrays[f"b{li}"]) for li in range(n_layers)]


__all__ = ["Layers", "layers_npz", "npz_arrays", "npz_layers"]
