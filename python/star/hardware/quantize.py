"""Float actor -> int16 fixed-point network, and a pure-NumPy reference of the integer arithmetic.

The formats and the rounding rule are those of ``cpp/include/star/fixed_point.hpp``
(documented in docs/fixed_point.md). In short, per layer ``l``::

    acc = W_q @ a + b_q * 2**(in_frac + w_frac - b_frac)          # exact, int64
    z   = sat16(floor((acc + 2**(s - 1)) / 2**s)),  s = in_frac + w_frac - out_frac
    a'  = tanh_q15(z) on hidden layers (z in Q3.12, a' in Q0.15), z on the last

with every scale a power of two: the input's format is calibrated on sample
inputs, each layer's weight and bias formats come from that layer's weight and
bias ranges, the output's format from the calibrated output range. The hidden
formats are fixed by the hardware tanh unit (Q3.12 in, Q0.15 out).

:func:`forward_q_reference` is the arithmetic written with NumPy int64 arrays.
The C++ core (``star._core.Int16Network``) and the exported C header
(``star.hardware.export``) are tested bit-exact against it.

A float actor is a list of ``(W, b)`` pairs, ``W`` of shape (out, in), tanh
after every layer but the last, or a torch ``nn.Sequential`` of ``Linear`` and
``Tanh`` modules (torch is imported only when such a module is passed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from star import _core
from star.layers import Layers

# Formats of the hardware tanh unit and the limits the C++ core enforces
# (cpp/include/star/fixed_point.hpp; tests/test_quantize.py pins them to star._core).
TANH_IN_FRAC = 12  # Q3.12 into tanh
HIDDEN_FRAC = 15  # Q0.15 out of tanh
MIN_FRAC = 0
MAX_FRAC = 30
MAX_BIAS_SHIFT = 40
WEIGHT_MAX = 32767  # weights are symmetric: -32768 is never used
TANH_SEGMENT_SHIFT = 11  # 2048 Q3.12 codes per tanh segment (16 segments)
TANH_EXTRA_BITS = 2  # of the tanh coefficients C1..C4


# --------------------------------------------------------------------------- tanh unit

# The hardware tanh's coefficients, C_k of segment s at [k][s] (int16, (5, 16)): read from
# the C++ core (cpp/include/star/tanh_unit.hpp holds the one literal;
# experiments/tanh/fit_tanh_poly.py found it). The arithmetic below is this module's own.
TANH_COEFFICIENTS = np.array(_core.tanh_coefficients(), dtype=np.int16)
TANH_COEFFICIENTS.setflags(write=False)


def _mulhrs(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The rounding multiply of the tanh unit (vpmulhrsw): (x y + 2^14) >> 15."""
    return (x * y + (1 << 14)) >> 15


def tanh_q15_reference(z: np.ndarray) -> np.ndarray:
    """The hardware tanh on int16 Q3.12 input, as Q0.15 int16 (elementwise).

    a = min(|z|, 32767), segment s = a >> 11, t = ((a & 2047) << 5) - 2^15, then
    p = C4; p = C_k + mulhrs(t, p) for k = 3, 2, 1; y = C0 + (mulhrs(t, p) >> 2);
    sign(z) y. A degree-4 piecewise polynomial in int16 arithmetic (docs/fixed_point.md).
    """
    z = np.asarray(z).astype(np.int64)
    a = np.minimum(np.abs(z), 32767)
    s = a >> TANH_SEGMENT_SHIFT
    t = ((a & ((1 << TANH_SEGMENT_SHIFT) - 1)) << (16 - TANH_SEGMENT_SHIFT)) - 32768
    c = TANH_COEFFICIENTS.astype(np.int64)
    p = c[4][s]
    for k in (3, 2, 1):
        p = c[k][s] + _mulhrs(t, p)
    y = c[0][s] + (_mulhrs(t, p) >> TANH_EXTRA_BITS)
    return np.where(z < 0, -y, y).astype(np.int16)


def tanh_max_error() -> tuple[float, int]:
    """(max |tanh_q15(z)/2^15 - tanh(z/2^12)| over all 65536 inputs, the worst z)."""
    z = np.arange(-32768, 32768, dtype=np.int64)
    err = np.abs(tanh_q15_reference(z) / 32768.0 - np.tanh(z / 4096.0))
    i = int(np.argmax(err))
    return float(err[i]), int(z[i])


# --------------------------------------------------------------------------- integer arithmetic


def round_half_up(v: np.ndarray) -> np.ndarray:
    """floor(v + 0.5) in float64 (the rounding rule of every quantisation step)."""
    return np.floor(np.asarray(v, dtype=np.float64) + 0.5)


def quantize_input_reference(x: np.ndarray, frac: int) -> np.ndarray:
    """sat16(floor(x * 2^frac + 0.5)) of float32 x, computed in float64 like the C++ core.

    Raises ValueError for NaN or inf.
    """
    v = np.asarray(x, dtype=np.float32).astype(np.float64) * float(2**frac)
    if not np.isfinite(v).all():
        bad = np.argwhere(~np.isfinite(v))[0]
        raise ValueError(f"input element {tuple(int(i) for i in bad)} is not finite (NaN or inf)")
    v = np.clip(v, -32768.0, 32767.0)
    return np.floor(v + 0.5).astype(np.int16)


def requantize_reference(acc: np.ndarray, shift: int) -> np.ndarray:
    """sat16(round_shift(acc, shift)): ties towards +inf for shift > 0, exact scaling for < 0."""
    acc = np.asarray(acc, dtype=np.int64)
    if shift > 0:
        q = (acc + np.int64(1 << (shift - 1))) // np.int64(1 << shift)
    elif shift == 0:
        q = acc
    else:
        lim = np.int64(1 << 31)
        q = np.clip(acc, -lim, lim) * np.int64(1 << (-shift))
    return np.clip(q, -32768, 32767).astype(np.int16)


# --------------------------------------------------------------------------- network types


@dataclass(frozen=True)
class LayerFormat:
    """Fixed-point formats of one layer (fractional bits) and its two shifts."""

    in_frac: int
    weight_frac: int
    bias_frac: int
    out_frac: int

    @property
    def shift(self) -> int:
        """Right shift of the accumulator (in_frac + weight_frac) to out_frac."""
        return self.in_frac + self.weight_frac - self.out_frac

    @property
    def bias_shift(self) -> int:
        """Left shift that puts the bias at the accumulator's scale."""
        return self.in_frac + self.weight_frac - self.bias_frac


def _layer_sizes(layers: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[int]:
    return [int(layers[0][0].shape[1])] + [int(W.shape[0]) for W, _ in layers]


def _num_params(layers: Sequence[tuple[np.ndarray, np.ndarray]]) -> int:
    return int(sum(W.size + b.size for W, b in layers))


@dataclass(frozen=True)
class FloatNetwork:
    """A float32 actor: (W (out, in), b (out,)) pairs, tanh after all but the last."""

    layers: tuple[tuple[np.ndarray, np.ndarray], ...]
    meta: dict[str, Any] = field(default_factory=dict)

    precision = "fp32"

    @property
    def layer_sizes(self) -> list[int]:
        return _layer_sizes(self.layers)

    @property
    def num_params(self) -> int:
        return _num_params(self.layers)

    @property
    def param_bytes(self) -> int:
        return 4 * self.num_params

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Float64 evaluation of the float32 weights (the reference function)."""
        return float_forward(self.layers, x)

    def to_core(self, tag: str = ""):
        from star import _core

        return _core.Fp32Network(list(self.layers), tag)


@dataclass(frozen=True)
class QuantizedNetwork:
    """An int16 actor: integer weights and biases plus their formats."""

    layers: tuple[tuple[np.ndarray, np.ndarray], ...]  # int16 (W (out, in), b (out,))
    weight_frac: tuple[int, ...]
    bias_frac: tuple[int, ...]
    input_frac: int
    output_frac: int
    meta: dict[str, Any] = field(default_factory=dict)

    precision = "int16"

    @property
    def layer_sizes(self) -> list[int]:
        return _layer_sizes(self.layers)

    @property
    def input_dim(self) -> int:
        return self.layer_sizes[0]

    @property
    def output_dim(self) -> int:
        return self.layer_sizes[-1]

    @property
    def num_params(self) -> int:
        return _num_params(self.layers)

    @property
    def param_bytes(self) -> int:
        return 2 * self.num_params

    def formats(self) -> list[LayerFormat]:
        n = len(self.layers)
        return [
            LayerFormat(
                in_frac=self.input_frac if li == 0 else HIDDEN_FRAC,
                weight_frac=self.weight_frac[li],
                bias_frac=self.bias_frac[li],
                out_frac=self.output_frac if li == n - 1 else TANH_IN_FRAC,
            )
            for li in range(n)
        ]

    def to_core(self, tag: str = ""):
        """The same network as a star._core.Int16Network (validates the formats)."""
        from star import _core

        return _core.Int16Network(
            list(self.layers),
            list(self.weight_frac),
            list(self.bias_frac),
            self.input_frac,
            self.output_frac,
            tag,
        )

    def quantize_input(self, x: np.ndarray) -> np.ndarray:
        return quantize_input_reference(x, self.input_frac)

    def forward_q(self, xq: np.ndarray) -> np.ndarray:
        """Integer network, NumPy reference: int16 (N, in) -> int16 (N, out)."""
        return forward_q_reference(self, xq)

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Float in, float32 out through the integer network (NumPy reference)."""
        yq = forward_q_reference(self, self.quantize_input(x))
        return yq.astype(np.float32) * np.float32(2.0**-self.output_frac)


def forward_q_reference(net: QuantizedNetwork, xq: np.ndarray) -> np.ndarray:
    """The integer network in NumPy int64 arithmetic (the definition the C++ core matches)."""
    a = np.asarray(xq)
    if a.dtype.kind not in "iu":
        raise ValueError(f"forward_q_reference takes integer input, got {a.dtype}")
    squeeze = a.ndim == 1
    a = np.atleast_2d(a).astype(np.int64)
    if a.shape[1] != net.input_dim:
        raise ValueError(f"input must have {net.input_dim} columns, got shape {np.shape(xq)}")
    if a.min(initial=0) < -32768 or a.max(initial=0) > 32767:
        raise ValueError("input values must lie in int16 range")
    fmts = net.formats()
    for li, ((W, b), f) in enumerate(zip(net.layers, fmts, strict=True)):
        acc = a @ W.astype(np.int64).T + b.astype(np.int64) * np.int64(1 << f.bias_shift)
        z = requantize_reference(acc, f.shift)
        a = (tanh_q15_reference(z) if li < len(net.layers) - 1 else z).astype(np.int64)
    out = a.astype(np.int16)
    return out[0] if squeeze else out


def float_forward(layers: Sequence[tuple[np.ndarray, np.ndarray]], x: np.ndarray) -> np.ndarray:
    """Float actor forward, float64 arithmetic on the given weights: (N, in) -> (N, out)."""
    a = np.asarray(x, dtype=np.float64)
    for li, (W, b) in enumerate(layers):
        a = a @ np.asarray(W, dtype=np.float64).T + np.asarray(b, dtype=np.float64)
        if li < len(layers) - 1:
            a = np.tanh(a)
    return a


# --------------------------------------------------------------------------- actor input


def as_float_layers(actor: Any) -> Layers:
    """A float actor as [(W float32 (out, in), b float32 (out,))].

    Accepts a sequence of (W, b) pairs, a FloatNetwork, a star._core.Fp32Network,
    or a torch module: an nn.Sequential of Linear and Tanh (Tanh between every
    two Linear, none after the last), or any Module whose Linear submodules, in
    registration order, form that chain.
    """
    if isinstance(actor, FloatNetwork):
        layers = list(actor.layers)
    elif isinstance(actor, QuantizedNetwork) or getattr(actor, "precision", None) == "int16":
        raise ValueError("an int16 network is not a float actor")
    elif getattr(actor, "precision", None) == "fp32" and callable(getattr(actor, "layers", None)):
        layers = actor.layers()  # star._core.Fp32Network
    elif _is_torch_module(actor):
        layers = _layers_from_torch(actor)
    else:
        try:
            layers = [(W, b) for W, b in actor]
        except (TypeError, ValueError):
            raise ValueError(
                "actor must be a list of (W, b) pairs, a FloatNetwork, an Fp32Network or a torch "
                f"module of Linear + Tanh layers, got {type(actor).__name__}"
            ) from None
    if not layers:
        raise ValueError("actor has no layers")
    out: Layers = []
    prev = None
    for li, (W, b) in enumerate(layers):
        W = np.asarray(W, dtype=np.float32)
        b = np.asarray(b, dtype=np.float32)
        if W.ndim != 2 or b.shape != (W.shape[0],):
            raise ValueError(
                f"layer {li}: W must be (out, in) and b (out,), got W {W.shape}, b {b.shape}"
            )
        if prev is not None and W.shape[1] != prev:
            raise ValueError(f"layer {li}: in={W.shape[1]} does not match the previous out={prev}")
        if not (np.isfinite(W).all() and np.isfinite(b).all()):
            raise ValueError(f"layer {li} has NaN or infinite weights")
        prev = W.shape[0]
        out.append((np.ascontiguousarray(W), np.ascontiguousarray(b)))
    return out


def _is_torch_module(obj: Any) -> bool:
    mod = type(obj).__module__ or ""
    if not (mod.startswith("torch") or hasattr(obj, "named_modules")):
        return False
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return False
    return isinstance(obj, torch.nn.Module)


def _layers_from_torch(module: Any) -> Layers:
    import torch

    nn = torch.nn
    if isinstance(module, nn.Sequential):
        mods = [m for m in module if not isinstance(m, (nn.Identity, nn.Flatten))]
        expect_linear = True
        for i, m in enumerate(mods):
            if expect_linear and not isinstance(m, nn.Linear):
                raise ValueError(
                    f"module {i} of the Sequential is {type(m).__name__}, expected Linear"
                )
            if not expect_linear and not isinstance(m, nn.Tanh):
                raise ValueError(
                    f"module {i} of the Sequential is {type(m).__name__}; STAR's actor uses Tanh "
                    "between Linear layers"
                )
            expect_linear = not expect_linear
        if not mods or not isinstance(mods[-1], nn.Linear):
            raise ValueError("the Sequential must end with a Linear layer (linear output)")
        linears = [m for m in mods if isinstance(m, nn.Linear)]
    else:
        linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
        if not linears:
            raise ValueError(f"{type(module).__name__} has no Linear layers")
    layers: Layers = []
    with torch.no_grad():
        for lin in linears:
            W = lin.weight.detach().to("cpu", torch.float32).numpy().copy()
            if lin.bias is not None:
                b = lin.bias.detach().to("cpu", torch.float32).numpy().copy()
            else:
                b = np.zeros(W.shape[0], dtype=np.float32)
            layers.append((W, b))
    return layers


# --------------------------------------------------------------------------- quantiser


def frac_for_max(max_abs: float) -> int:
    """Most fractional bits f in [0, 30] with floor(max_abs * 2^f + 0.5) <= 32767.

    This is NNoM's dec_bits = 15 - ceil(log2 max|x|), made exact at powers of two.
    A zero range gets 15 (Q0.15).
    """
    m = float(max_abs)
    if not math.isfinite(m) or m < 0:
        raise ValueError(f"range must be a finite number >= 0, got {max_abs}")
    if m == 0.0:
        return HIDDEN_FRAC
    for f in range(MAX_FRAC, MIN_FRAC - 1, -1):
        if math.floor(m * 2.0**f + 0.5) <= 32767:
            return f
    return MIN_FRAC  # |x| > 32767: saturates even at Q15.0


def _quantize_array(v: np.ndarray, frac: int, lo: int) -> np.ndarray:
    q = round_half_up(np.asarray(v, dtype=np.float64) * 2.0**frac)
    return np.clip(q, lo, 32767).astype(np.int16)


def quantize(
    actor: Any,
    sample_inputs: np.ndarray,
    *,
    input_max: float | None = None,
    output_max: float | None = None,
    output_margin: float = 1.0,
) -> QuantizedNetwork:
    """Quantise a float actor to int16 with per-layer power-of-two scales.

    sample_inputs (N, in): calibration inputs (e.g. observations from the task
    space). The input format is chosen from max |sample_inputs| (or input_max),
    the output format from max |actor(sample_inputs)| * output_margin (or
    output_max); values beyond a format's range saturate. Weights and biases
    of each layer get the most fractional bits their range allows; a bias is
    kept within MAX_BIAS_SHIFT bits of its accumulator.
    """
    layers = as_float_layers(actor)
    x = np.asarray(sample_inputs, dtype=np.float32)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != layers[0][0].shape[1] or x.shape[0] == 0:
        raise ValueError(
            f"sample_inputs must have shape (N >= 1, {layers[0][0].shape[1]}), "
            f"got {np.shape(sample_inputs)}"
        )
    if not np.isfinite(x).all():
        raise ValueError("sample_inputs contain NaN or inf")
    if output_margin <= 0:
        raise ValueError(f"output_margin must be > 0, got {output_margin}")

    in_range = float(np.abs(x).max()) if input_max is None else float(input_max)
    input_frac = frac_for_max(in_range)
    y = float_forward(layers, x)
    out_range = float(np.abs(y).max()) * output_margin if output_max is None else float(output_max)
    output_frac = frac_for_max(out_range)

    qlayers: list[tuple[np.ndarray, np.ndarray]] = []
    wf: list[int] = []
    bf: list[int] = []
    notes: list[str] = []
    for li, (W, b) in enumerate(layers):
        in_frac = input_frac if li == 0 else HIDDEN_FRAC
        w_frac = frac_for_max(float(np.abs(W).max()))
        acc_frac = in_frac + w_frac
        natural = frac_for_max(float(np.abs(b).max()))
        b_frac = min(natural, acc_frac, MAX_FRAC)
        floor_frac = max(MIN_FRAC, acc_frac - MAX_BIAS_SHIFT)
        if b_frac < floor_frac:
            notes.append(
                f"layer {li}: bias format raised from {b_frac} to {floor_frac} fractional bits"
            )
            b_frac = floor_frac
        qlayers.append(
            (_quantize_array(W, w_frac, -WEIGHT_MAX), _quantize_array(b, b_frac, -32768))
        )
        wf.append(w_frac)
        bf.append(b_frac)

    # Calibration statistics: how often the fixed hidden format Q3.12 saturates
    # (harmless: tanh(8) = 1 - 2.3e-7) and how often inputs / outputs do.
    a = x.astype(np.float64)
    hidden_sat = []
    for W, b in layers[:-1]:
        z = a @ W.astype(np.float64).T + b.astype(np.float64)
        hidden_sat.append(float(np.mean(np.abs(z) >= 8.0)))
        a = np.tanh(z)
    meta = {
        "calibration": {
            "samples": int(x.shape[0]),
            "input_max": in_range,
            "output_max": out_range,
            "output_margin": output_margin,
            "hidden_saturation_fraction": hidden_sat,
        },
        "notes": notes,
    }
    return QuantizedNetwork(
        layers=tuple(qlayers),
        weight_frac=tuple(wf),
        bias_frac=tuple(bf),
        input_frac=input_frac,
        output_frac=output_frac,
        meta=meta,
    )


def quantization_error(
    actor: Any, sample_inputs: np.ndarray, qnet: QuantizedNetwork | None = None, **quantize_kw: Any
) -> dict[str, Any]:
    """fp32-vs-int16 output error of an actor on sample inputs.

    Quantises the actor on the same inputs unless qnet is given. The float side
    is the float32 weights evaluated in float64; the int16 side is the exact
    integer network (NumPy reference, bit-identical to star._core). Units are
    the actor's output units (radians for STAR's joint targets).
    """
    layers = as_float_layers(actor)
    if qnet is None:
        qnet = quantize(layers, sample_inputs, **quantize_kw)
    x = np.asarray(sample_inputs, dtype=np.float32)
    if x.ndim == 1:
        x = x[None, :]
    ref = float_forward(layers, x)
    yq = forward_q_reference(qnet, quantize_input_reference(x, qnet.input_frac))
    got = yq.astype(np.float64) * 2.0**-qnet.output_frac
    err = np.abs(got - ref)
    lsb = 2.0**-qnet.output_frac
    return {
        "samples": int(x.shape[0]),
        "max_abs": float(err.max()),
        "mean_abs": float(err.mean()),
        "rms": float(np.sqrt(np.mean(err**2))),
        "max_abs_per_output": [float(v) for v in err.max(axis=0)],
        "output_lsb": lsb,
        "max_abs_in_lsb": float(err.max() / lsb),
        "relative_to_output_range": float(err.max() / max(np.abs(ref).max(), 1e-30)),
        "input_saturated_fraction": float(
            np.mean(np.abs(x.astype(np.float64) * 2.0**qnet.input_frac) >= 32767.0)
        ),
        "output_saturated_fraction": float(np.mean((yq == 32767) | (yq == -32768))),
        "input_frac": qnet.input_frac,
        "output_frac": qnet.output_frac,
    }
