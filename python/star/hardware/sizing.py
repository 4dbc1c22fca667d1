"""Memory-aware sizing of the actor (Algorithm 1, line 1).

The actor is a fully connected network with 4 hidden layers of K units and
tanh activations (paper IV-A): 5 Linear layers

    (n + 7) -> K -> K -> K -> K -> n

for a robot with n joints (observation of Eq. (2): q_cur (n), p_cur (3),
p_tar (3), d (1)). Its parameter count, weights and biases, is

    params(K) = sum over the 5 layers of in * out + out
              = 3 K^2 + (2 n + 11) K + n.

Only the actor is deployed on the accelerator, so only the actor is sized to
the budget M; the critic used during training may be larger and is never
counted. Bytes = params * bytes per parameter of the precision (fp32: 4,
int16: 2). Scales and other metadata of a quantised network are not counted
(the paper counts NN size as weights and biases).

Budget strings: "32KiB" = 32 * 1024 bytes, "16KB" = 16 * 1000 bytes (SI),
"1MiB" = 1024**2, "1MB" = 1000**2, "4096" or "4096B" = bytes. The paper writes
"KB" loosely for powers of two (8 KB, 32 KB, 1 MB); STAR's command line takes
the unit literally, so use KiB / MiB to mean what the paper means.
"""

from __future__ import annotations

import re

BYTES_PER_PARAM: dict[str, int] = {"fp32": 4, "int16": 2}
#: the precisions an actor is deployed at, the one list (the accelerator's arithmetic)
PRECISIONS: tuple[str, ...] = tuple(BYTES_PER_PARAM)
N_HIDDEN_LAYERS = 4

_UNITS: dict[str, int] = {
    "": 1,
    "b": 1,
    "kb": 1000,
    "mb": 1000**2,
    "gb": 1000**3,
    "kib": 1024,
    "mib": 1024**2,
    "gib": 1024**3,
}


class BudgetTooSmallError(ValueError):
    """The memory budget cannot hold even the K = 1 actor."""


def parse_budget(text: str | int) -> int:
    """Bytes in a budget such as "32KiB" (32768), "16KB" (16000), "1MiB", "4096".

    KiB/MiB/GiB are powers of 1024, KB/MB/GB powers of 1000, B or no unit bytes.
    Case-insensitive; a fractional number is allowed if it gives whole bytes.
    """
    if isinstance(text, int) and not isinstance(text, bool):
        if text <= 0:
            raise ValueError(f"memory budget must be positive, got {text} bytes")
        return text
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([a-zA-Z]*)\s*", str(text))
    if m is None or m.group(2).lower() not in _UNITS:
        raise ValueError(
            f"cannot parse memory budget {text!r}; use e.g. 32KiB (=32768 bytes), "
            "16KB (=16000 bytes), 1MiB, or a plain number of bytes"
        )
    value = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if value <= 0 or value != int(value):
        raise ValueError(f"memory budget {text!r} is not a positive whole number of bytes")
    return int(value)


def format_bytes(n: int) -> str:
    """Human form of a byte count using binary units: 32768 -> '32KiB'."""
    for unit, size in (("MiB", 1024**2), ("KiB", 1024)):
        if n >= size and n % size == 0:
            return f"{n // size}{unit}"
    return f"{n}B"


def layer_sizes(dof: int, K: int) -> list[tuple[int, int]]:
    """(in, out) of the actor's 5 Linear layers for n = dof joints and width K."""
    if dof < 1 or K < 1:
        raise ValueError(f"dof and K must be >= 1, got dof={dof}, K={K}")
    dims = [dof + 7] + [K] * N_HIDDEN_LAYERS + [dof]
    return list(zip(dims[:-1], dims[1:], strict=True))


def actor_params(dof: int, K: int) -> int:
    """Weights plus biases of the actor with hidden width K."""
    return sum(i * o + o for i, o in layer_sizes(dof, K))


def actor_bytes(dof: int, K: int, precision: str = "fp32") -> int:
    """Bytes the actor occupies at `precision` ("fp32" or "int16")."""
    return actor_params(dof, K) * _bytes_per_param(precision)


def check_precision(precision: str) -> str:
    """`precision` if it is one of PRECISIONS, else ValueError naming them."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return precision


def _bytes_per_param(precision: str) -> int:
    try:
        return BYTES_PER_PARAM[precision]
    except KeyError:
        raise ValueError(
            f"unknown precision {precision!r}; known: {sorted(BYTES_PER_PARAM)}"
        ) from None


def max_hidden_width(budget: int | str, dof: int, precision: str = "fp32") -> int:
    """Largest K whose actor fits `budget` bytes at `precision` (Algorithm 1, line 1).

    Raises BudgetTooSmallError, stating the minimum, if even K = 1 does not fit.
    """
    M = parse_budget(budget)
    need = actor_bytes(dof, 1, precision)
    if need > M:
        raise BudgetTooSmallError(
            f"a memory budget of {M} bytes cannot hold the smallest actor for {dof} joints "
            f"(K = 1 needs {need} bytes at {precision}); the minimum budget is {need} bytes"
        )
    lo, hi = 1, 2
    while actor_bytes(dof, hi, precision) <= M:
        lo, hi = hi, hi * 2
    while hi - lo > 1:  # actor_bytes is increasing in K: lo fits, hi does not
        mid = (lo + hi) // 2
        if actor_bytes(dof, mid, precision) <= M:
            lo = mid
        else:
            hi = mid
    return lo


#: Per-robot STAR design points (issue: Panda 32 KiB fp32 / 16 KiB int16 at P = 128,
#: DRV90L 8 KiB fp32 / 4 KiB int16 at P = 512); the heuristic's per-network size
#: never falls below STAR's (paper IV-B: 128 KB -> 8 KB for DRV90L).
DESIGN_BYTES = {
    "panda": {"fp32": 32 * 1024, "int16": 16 * 1024},
    "drv90l": {"fp32": 8 * 1024, "int16": 4 * 1024},
}
