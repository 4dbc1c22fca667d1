"""Export int16 networks as one self-contained C99 header for an embedded program.

    star export --network actor-int16.npz --header star_actor.h

The header holds the weights as ``static const int16_t`` arrays, the formats
(fractional bits and shifts) as constants, the tanh unit's coefficients, and ``static
inline`` inference functions using only <stdint.h> integer arithmetic: no
malloc (activations live in two stack buffers of the widest layer), no libm,
no Eigen. It compiles as C99 (-std=c99 -Wall -Wextra -Werror -pedantic) and as
C++ (``extern "C"`` guards), and computes bit for bit what
star._core.Int16Network computes (docs/fixed_point.md; tests/test_export.py).

The code of the header is a real C file, cpp/embedded/star_engine.c (installed as
star/embedded/star_engine.c; compiled on its own as C99 and checked by clang-format):
this module writes the per-network data (macros, weight arrays, tables, the tanh
coefficients from star._core, the one table of cpp/include/star/tanh_unit.hpp) and
copies that file's "// export: NAME" sections between them, with star_ / STAR_
replaced by the prefix.

API of a header made with prefix ``star`` (the default; ``--prefix`` changes
every symbol, so several headers can live in one program)::

    STAR_INPUT_DIM, STAR_OUTPUT_DIM, STAR_INPUT_FRAC, STAR_OUTPUT_FRAC, STAR_NUM_NETWORKS, ...
    void star_infer_q(const int16_t *x, int16_t *y);   int16 in (Q.INPUT_FRAC) and out
    int  star_infer(const float *x, float *y);         0, or -1 if an input is NaN / inf
    int  star_infer_q_net(int k, const int16_t *x, int16_t *y);   network k; -1 if k is bad
    int  star_infer_net(int k, const float *x, float *y);
    void star_clip_joints(float *q);   a pool's robot's joint limits (star_joint_lo / _hi)
    void star_fk(const double *q, double *p);   its forward kinematics: joints (rad) -> the
                                       end-effector site (m), for the state p_cur, d (libm)

Weight pools. ``render_header`` takes a list of networks (one per partition,
all of one input and output width); with ``partitions=P`` it also emits
``int star_select_partition(double x, double y, double z)``, the weight
selector of paper III-D with the arithmetic of cpp/include/star/selector.hpp
(phi = atan2(x, y) folded into [0, 2 pi), sector floor(phi / (2 pi / P)),
-1 for non-finite input). That one function calls atan2 and floor, so a pool
header with a selector needs libm (link with -lm); it is the only libm use,
and it agrees exactly with the C++ selector when both use the same libm
(tested against star._core.partition_of). With a selector it also emits
``int star_select_network(double x, double y, double z)``, the network to load
for a target: its partition k, or, for a partition with an inner actor (a split
sector behind the base, star.learning.arm_family.inner_band), network P + j when
hypot(x, y) is below that actor's radius (j: the actor's place among the inner
actors, by partition); it agrees with star.pool.WeightPool.select. A header
without a selector needs no libm at all, unless it carries the robot's forward
kinematics (``kinematics=``, every header `star export --pool` writes): ``star_fk`` calls
cos and sin, in double, the chain of star.kinematics.robots, so that a program can build
an actor's Eq. (2) state [q_cur, p_cur, p_tar, d] from the arm's joints alone as
star.PoolPolicy does (tests/test_export.py: cpp/examples/pool_example.c agrees with it on
every partition of shipped pools).
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from star.files import atomic_write_bytes, sha256_file
from star.hardware.network_file import load_network
from star.hardware.quantize import (
    HIDDEN_FRAC,
    TANH_IN_FRAC,
    FloatNetwork,
    QuantizedNetwork,
    quantize,
)

_PREFIX = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

#: The engine's C source: installed as star/embedded/ (CMakeLists.txt), or the source
#: tree's cpp/embedded/ (an editable install).
ENGINE_FILE = "star_engine.c"
#: Its sections, each copied into a header in this order among the generated data.
ENGINE_SECTIONS = ("clip", "fk", "types", "engine", "single", "selector", "network_selector")
_SECTION = re.compile(r"^// export: (\w+)\n(.*?)^// export: end\n", re.M | re.S)
_MARKER = re.compile(r"^// export:", re.M)
_ENGINE_SYMBOL = re.compile(r"\b(star_|STAR_)")


def engine_path() -> Path:
    """cpp/embedded/star_engine.c, the C code of every header: installed, or the source
    tree's."""
    here = Path(__file__).resolve().parent
    for candidate in (
        here.parent / "embedded" / ENGINE_FILE,
        here.parents[2] / "cpp" / "embedded" / ENGINE_FILE,
    ):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"STAR's embedded engine ({ENGINE_FILE}) was not found in {here.parent / 'embedded'} "
        "nor in the source tree's cpp/embedded/; reinstall the package (pip install .)"
    )


def engine_sections(path: str | os.PathLike | None = None) -> dict[str, str]:
    """The sections of the engine file (its code between "// export: NAME" and
    "// export: end" lines), by name, with the symbol prefix star_ / STAR_."""
    path = Path(path) if path is not None else engine_path()
    text = path.read_text(encoding="utf-8")
    sections: dict[str, str] = {}
    for m in _SECTION.finditer(text):
        name, body = m.group(1), m.group(2)
        if name in sections or _MARKER.search(body):
            raise ValueError(f"{path}: section {name!r} is repeated or has no end")
        sections[name] = body
    missing = [n for n in ENGINE_SECTIONS if n not in sections]
    if missing or len(_MARKER.findall(text)) != 2 * len(sections):
        raise ValueError(f"{path}: sections {missing} missing, or a marker outside a section")
    return sections


def _engine_code(sections: dict[str, str], name: str, p: str, P: str) -> str:
    """Section `name` with the header's prefix: star_ -> p_, STAR_ -> P_ (at the start of
    an identifier)."""
    return _ENGINE_SYMBOL.sub(
        lambda m: f"{p}_" if m.group(1) == "star_" else f"{P}_", sections[name]
    )


def _c_array(name: str, values: np.ndarray, per_line: int = 16) -> str:
    flat = [int(v) for v in np.asarray(values).ravel()]
    lines = []
    for i in range(0, len(flat), per_line):
        lines.append("    " + ", ".join(_c_int16(v) for v in flat[i : i + per_line]) + ",")
    body = "\n".join(lines) if lines else "    0,"
    return f"static const int16_t {name}[{max(len(flat), 1)}] = {{\n{body}\n}};\n"


def _c_array2d(name: str, values: np.ndarray) -> str:
    rows = ",\n".join("    {" + ", ".join(_c_int16(int(v)) for v in r) + "}" for r in values)
    return f"static const int16_t {name}[{values.shape[0]}][{values.shape[1]}] = {{\n{rows}\n}};\n"


def _c_int16(v: int) -> str:
    # -32768 written as an expression: the literal 32768 does not fit int16_t.
    return "(-32767 - 1)" if v == -32768 else str(v)


def _banner_lines(
    source: str | None,
    nets: Sequence[QuantizedNetwork],
    partitions: int | None,
    fk: bool = False,
):
    from star import __version__

    lines = [
        f"Auto-generated by STAR {__version__} (star.hardware.export) -- do not edit.",
        f"Made from: {source}" if source else "Made from: an in-memory network",
    ]
    for k, n in enumerate(nets):
        sizes = " -> ".join(str(s) for s in n.layer_sizes)
        lines.append(
            f"Network {k}: {sizes}, int16, {n.num_params} params ({n.param_bytes} bytes), "
            f"input Q{15 - n.input_frac}.{n.input_frac}, "
            f"output Q{15 - n.output_frac}.{n.output_frac}"
        )
    if partitions is not None:
        lines.append(
            f"Weight pool: {len(nets)} networks, selector over P = {partitions} azimuth sectors "
            "(star_select_partition needs libm: link with -lm)."
        )
    uses = (["the selector"] if partitions is not None else []) + (["the kinematics"] if fk else [])
    lines += [
        "Arithmetic: docs/fixed_point.md -- exact integer, bit-identical to "
        "star._core.Int16Network.",
        "Needs: C99 or C++, <stdint.h>. No malloc, no Eigen"
        + (f"; libm only for {' and '.join(uses)}." if uses else ", no libm."),
    ]
    return lines


def _header_networks(
    networks: QuantizedNetwork | Sequence[QuantizedNetwork],
    prefix: str,
    partitions: int | None,
    n_inner: int = 0,
) -> list[QuantizedNetwork]:
    """The networks of a header, checked: int16, one shape of input and output, a C
    prefix, one network per partition."""
    nets = [networks] if isinstance(networks, QuantizedNetwork) else list(networks)
    if not nets:
        raise ValueError("nothing to export: no networks")
    for k, n in enumerate(nets):
        if not isinstance(n, QuantizedNetwork):
            raise ValueError(
                f"network {k} is {type(n).__name__}; the header holds int16 networks "
                "(quantise with star.hardware.quantize.quantize first)"
            )
        n.to_core()  # the C++ core validates formats and weight ranges
    if not _PREFIX.fullmatch(prefix):  # fullmatch: "$" would let a trailing newline in
        raise ValueError(f"prefix {prefix!r} is not a C identifier")
    in_dims = {n.input_dim for n in nets}
    out_dims = {n.output_dim for n in nets}
    if len(in_dims) != 1 or len(out_dims) != 1:
        raise ValueError(
            "all networks of a header need one input and one output width, "
            f"got {in_dims} -> {out_dims}"
        )
    if partitions is not None:
        if partitions < 1:
            raise ValueError(f"partitions must be >= 1, got {partitions}")
        if partitions + n_inner != len(nets):
            raise ValueError(
                f"a pool of P = {partitions} partitions and {n_inner} inner actors needs "
                f"{partitions + n_inner} networks, "
                f"got {len(nets)}"
            )
    return nets


def render_header(
    networks: QuantizedNetwork | Sequence[QuantizedNetwork],
    *,
    prefix: str = "star",
    source: str | None = None,
    partitions: int | None = None,
    joint_limits: tuple[Sequence[float], Sequence[float]] | None = None,
    inner: Sequence[tuple[int, float]] = (),
    kinematics: tuple[Any, Any, Any] | None = None,
) -> str:
    """The C99 header text for one network or a pool (see the module docstring).

    joint_limits (lo, hi, rad, one per output): also emit {p}_joint_lo / _hi and
    {p}_clip_joints(float *q), the clipping the runtime applies to an actor's output.
    kinematics (rot (n, 3, 3), trans (n, 3), tip (3,), m): the robot's chain (see
    {p}_fk in cpp/embedded/star_engine.c), emitted as {p}_fk_rot / _trans / _tip with
    {p}_fk(const double *q, double *p).
    inner: (partition, r_xy_max in m) of each inner actor, by partition; their networks
    follow the P partitions' in that order."""
    from star import _core

    inner = sorted((int(i), float(r)) for i, r in inner)
    if inner and partitions is None:
        raise ValueError("inner actors belong to a pool: give partitions=P too")
    if any(not 0 <= i < (partitions or 0) or not r > 0 for i, r in inner) or len(
        {i for i, _ in inner}
    ) != len(inner):
        raise ValueError(f"inner actors need distinct partitions in [0, P) and radii > 0: {inner}")
    nets = _header_networks(networks, prefix, partitions, len(inner))
    p, P = prefix.lower(), prefix.upper()
    engine = engine_sections()

    def code(name: str) -> str:
        return _engine_code(engine, name, p, P)

    guard = f"{P}_GENERATED_H_{hashlib.sha256(p.encode()).hexdigest()[:8].upper()}"
    max_width = max(max(n.layer_sizes) for n in nets)
    out: list[str] = []
    out.append(
        "/*\n"
        + "".join(
            f" * {line}\n"
            for line in _banner_lines(source, nets, partitions, kinematics is not None)
        )
        + " */\n"
    )
    out.append(f"#ifndef {guard}\n#define {guard}\n\n#include <stdint.h>\n")
    if partitions is not None or kinematics is not None:
        uses = ["atan2, floor, hypot: the selectors"] if partitions is not None else []
        uses += [f"cos, sin: {p}_fk"] if kinematics is not None else []
        out.append(f"#include <math.h> /* {'; '.join(uses)} */\n")
    out.append('\n#ifdef __cplusplus\nextern "C" {\n#endif\n\n')

    n0 = nets[0]
    out.append(f"#define {P}_NUM_NETWORKS {len(nets)}\n")
    out.append(f"#define {P}_INPUT_DIM {n0.input_dim}\n#define {P}_OUTPUT_DIM {n0.output_dim}\n")
    out.append(f"#define {P}_MAX_WIDTH {max_width}\n")
    out.append(f"#define {P}_TANH_IN_FRAC {TANH_IN_FRAC} /* hidden pre-activations: Q3.12 */\n")
    out.append(f"#define {P}_HIDDEN_FRAC {HIDDEN_FRAC} /* hidden activations: Q0.15 */\n")
    if len(nets) == 1:
        out.append(
            f"#define {P}_INPUT_FRAC {n0.input_frac}\n#define {P}_OUTPUT_FRAC {n0.output_frac}\n"
        )
        out.append(f"#define {P}_NUM_LAYERS {len(n0.layers)}\n")
    if partitions is not None:
        out.append(f"#define {P}_NUM_PARTITIONS {partitions}\n")
    out.append("\n")
    if joint_limits is not None:
        out.append(_limits_block(p, P, joint_limits, n0.output_dim) + code("clip") + "\n")
    if kinematics is not None:
        out.append(_fk_block(p, P, kinematics, n0.output_dim) + code("fk") + "\n")
    out.append(code("types") + "\n")
    out.append(_networks_block(p, P, nets))
    out.append(
        "/* tanh unit: C_k of segment s at [k][s], a degree-4 piecewise polynomial of a\n"
        ' * Q3.12 input, 16 segments of 0.5 (docs/fixed_point.md, "The tanh unit") */\n'
    )
    # The table of cpp/include/star/tanh_unit.hpp (the engine file holds none).
    out.append(_c_array2d(f"{p}_tanh_coef", _core.tanh_coefficients()))
    out.append("\n" + code("engine"))
    if len(nets) == 1:
        out.append("\n" + code("single"))
    if partitions is not None:
        out.append("\n" + code("selector"))
        out.append(_inner_block(p, P, inner) + "\n" + code("network_selector"))
    out.append('\n#ifdef __cplusplus\n} /* extern "C" */\n#endif\n\n')
    out.append(f"#endif /* {guard} */\n")
    return "".join(out)


def _networks_block(p: str, P: str, nets: Sequence[QuantizedNetwork]) -> str:
    """Every network's weight arrays, shifts and layer table, and the network table."""
    out: list[str] = []
    for k, n in enumerate(nets):
        fmts = n.formats()
        out.append(f"/* network {k} */\n")
        for li, ((W, b), f) in enumerate(zip(n.layers, fmts, strict=True)):
            out.append(
                f"#define {P}_N{k}_L{li}_SHIFT {f.shift} /* Q{15 - f.in_frac}.{f.in_frac} x "
                f"Q{15 - f.weight_frac}.{f.weight_frac} -> Q{15 - f.out_frac}.{f.out_frac} */\n"
            )
            out.append(
                f"#define {P}_N{k}_L{li}_BIAS_SHIFT {f.bias_shift} "
                f"/* bias Q{15 - f.bias_frac}.{f.bias_frac} */\n"
            )
            out.append(_c_array(f"{p}_n{k}_w{li}", W))
            out.append(_c_array(f"{p}_n{k}_b{li}", b))
        out.append(f"static const {p}_layer_t {p}_n{k}_layers[{len(n.layers)}] = {{\n")
        last = len(n.layers) - 1
        for li, (W, _b) in enumerate(n.layers):
            out.append(
                f"    {{{p}_n{k}_w{li}, {p}_n{k}_b{li}, {W.shape[1]}, {W.shape[0]}, "
                f"{P}_N{k}_L{li}_SHIFT, {P}_N{k}_L{li}_BIAS_SHIFT, {0 if li == last else 1}}},\n"
            )
        out.append("};\n\n")
    out.append(f"static const {p}_network_t {p}_networks[{P}_NUM_NETWORKS] = {{\n")
    for k, n in enumerate(nets):
        out.append(f"    {{{p}_n{k}_layers, {len(n.layers)}, {n.input_frac}, {n.output_frac}}},\n")
    out.append("};\n\n")
    return "".join(out)


def _inner_block(p: str, P: str, inner: Sequence[tuple[int, float]]) -> str:
    """The inner actors' table and the network selector (see the module docstring)."""
    n = len(inner)
    parts = ", ".join(str(i) for i, _ in inner) or "0"
    radii = ", ".join(repr(r) for _, r in inner) or "0.0"
    return (
        f"\n#define {P}_NUM_INNER {n}\n"
        f"/* partitions with an inner actor (network {P}_NUM_PARTITIONS + j), and its radius "
        "(m) */\n"
        f"static const int32_t {p}_inner_partition[{max(n, 1)}] = {{{parts}}};\n"
        f"static const double {p}_inner_r_xy[{max(n, 1)}] = {{{radii}}};\n"
    )


def _limits_block(p: str, P: str, limits: tuple[Sequence[float], Sequence[float]], n: int) -> str:
    lo, hi = (np.asarray(v, dtype=np.float64) for v in limits)
    if lo.shape != (n,) or hi.shape != (n,) or not np.all(lo < hi):
        raise ValueError(f"joint_limits must be (lo, hi) of {n} values with lo < hi each")

    def arr(v: np.ndarray) -> str:
        return ", ".join(f"{x:.9g}f" for x in v)

    return (
        "/* Joint limits (rad) of the robot the pool was trained for; the runtime clips\n"
        " * every actor output to them before the servo gets it. */\n"
        f"static const float {p}_joint_lo[{P}_OUTPUT_DIM] = {{{arr(lo)}}};\n"
        f"static const float {p}_joint_hi[{P}_OUTPUT_DIM] = {{{arr(hi)}}};\n"
    )


def _fk_block(p: str, P: str, chain: tuple[Any, Any, Any], n: int) -> str:
    """The robot's kinematic chain as double arrays (exact: repr round-trips a float64)."""
    rot, trans, tip = (np.asarray(v, dtype=np.float64) for v in chain)
    if rot.shape != (n, 3, 3) or trans.shape != (n, 3) or tip.shape != (3,):
        raise ValueError(
            f"kinematics must be (rot ({n}, 3, 3), trans ({n}, 3), tip (3,)), got shapes "
            f"{rot.shape}, {trans.shape}, {tip.shape}"
        )
    if not (np.isfinite(rot).all() and np.isfinite(trans).all() and np.isfinite(tip).all()):
        raise ValueError("kinematics must be finite numbers")

    def vec(v: np.ndarray) -> str:
        return "{" + ", ".join(repr(float(x)) for x in v) + "}"

    rows = ",\n".join("    {" + ", ".join(vec(r) for r in m) + "}" for m in rot)
    tr = ",\n".join(f"    {vec(t)}" for t in trans)
    return (
        "/* Kinematic chain (m) of the robot the pool was trained for (star.kinematics.\n"
        " * robots): joint k's frame in the frame after joint k - 1, the end-effector site\n"
        f" * ({p}_fk). */\n"
        f"static const double {p}_fk_rot[{P}_OUTPUT_DIM][3][3] = {{\n{rows}\n}};\n"
        f"static const double {p}_fk_trans[{P}_OUTPUT_DIM][3] = {{\n{tr}\n}};\n"
        f"static const double {p}_fk_tip[3] = {vec(tip)};\n"
    )


def export_header(
    network: Any,
    header: str | os.PathLike,
    *,
    prefix: str = "star",
    calibration: np.ndarray | None = None,
    partitions: int | None = None,
) -> Path:
    """Write the header for a network file path, a QuantizedNetwork or a list of them.

    A float network (fp32 file or FloatNetwork) is quantised first with
    `calibration` inputs (required then). Writes atomically; returns the path.
    """
    source = None
    items = network if isinstance(network, (list, tuple)) else [network]
    nets: list[QuantizedNetwork] = []
    sources: list[str] = []
    for item in items:
        if isinstance(item, (str, os.PathLike)):
            path = Path(item)
            net = load_network(path)
            sources.append(f"{path.name} (sha256 {sha256_file(path)[:16]}...)")
        else:
            net = item
        if isinstance(net, FloatNetwork) or not isinstance(net, QuantizedNetwork):
            if calibration is None:
                raise ValueError(
                    "the network is fp32; the header holds int16 networks. Quantise it first "
                    "(star.hardware.quantize.quantize) or pass calibration inputs "
                    "(--calibration FILE.npy)"
                )
            net = quantize(
                net if not isinstance(net, FloatNetwork) else list(net.layers), calibration
            )
        nets.append(net)
    if sources:
        source = ", ".join(sources)
    text = render_header(
        nets if len(nets) > 1 else nets[0], prefix=prefix, source=source, partitions=partitions
    )
    return atomic_write_bytes(header, text.encode(), "--header")
