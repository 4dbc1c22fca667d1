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
import math
import os
import re
import struct
import zlib
from collections.abc import Sequence
from decimal import Decimal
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
from star.paths import cpp_file

_PREFIX = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

#: The engine's C source: installed as star/embedded/ (CMakeLists.txt), or the source
#: tree's cpp/embedded/ (an editable install).
ENGINE_FILE = "star_engine.c"
#: Its sections, each copied into a header in this order among the generated data.
ENGINE_SECTIONS = (
    "config",
    "clip",
    "fk",
    "types",
    "engine",
    "tables",
    "single",
    "stream",
    "selector",
    "network_selector",
)
_SECTION = re.compile(r"^// export: (\w+)\n(.*?)^// export: end\n", re.M | re.S)
_MARKER = re.compile(r"^// export:", re.M)
_ENGINE_SYMBOL = re.compile(r"\b(star_|STAR_)")


def engine_path() -> Path:
    """cpp/embedded/star_engine.c, the C code of every header: installed, or the source
    tree's."""
    return cpp_file("embedded", ENGINE_FILE)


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


def _c_array(name: str, values: np.ndarray, per_line: int = 16, P: str = "STAR") -> str:
    flat = [int(v) for v in np.asarray(values).ravel()]
    lines = []
    for i in range(0, len(flat), per_line):
        lines.append("    " + ", ".join(_c_int16(v) for v in flat[i : i + per_line]) + ",")
    body = "\n".join(lines) if lines else "    0,"
    return f"static const int16_t {name}[{max(len(flat), 1)}] {P}_WEIGHTS_ATTR = {{\n{body}\n}};\n"


def _c_array2d(name: str, values: np.ndarray, storage: str, P: str) -> str:
    rows = ",\n".join("    {" + ", ".join(_c_int16(int(v)) for v in r) + "}" for r in values)
    return (
        f"{storage} const int16_t {name}[{values.shape[0]}][{values.shape[1]}] {P}_WEIGHTS_ATTR"
        f" = {{\n{rows}\n}};\n"
    )


def _c_int16(v: int) -> str:
    # -32768 written as an expression: the literal 32768 does not fit int16_t.
    return "(-32767 - 1)" if v == -32768 else str(v)


def _banner_lines(
    source: str | None,
    nets: Sequence[QuantizedNetwork],
    partitions: int | None,
    fk: bool = False,
    blob_id: int | None = None,
):
    from star import __version__

    lines = [
        f"Auto-generated by STAR {__version__} (star.hardware.export) -- do not edit.",
        f"Made from: {source}" if source else "Made from: an in-memory network",
    ]
    for k, n in enumerate(nets[:8]):
        sizes = " -> ".join(str(s) for s in n.layer_sizes)
        lines.append(
            f"Network {k}: {sizes}, int16, {n.num_params} params ({n.param_bytes} bytes), "
            f"input Q{15 - n.input_frac}.{n.input_frac}, "
            f"output Q{15 - n.output_frac}.{n.output_frac}"
        )
    if len(nets) > 8:
        lines.append(f"... and {len(nets) - 8} more networks of these shapes")
    if partitions is not None:
        lines.append(
            f"Weight pool: {len(nets)} networks, selector over P = {partitions} azimuth sectors "
            "(exact integer arithmetic, no libm)."
        )
    if blob_id is not None:
        lines.append(
            f"Streamed: the weights are in the blob of id 0x{blob_id:08x} (star export --blob), "
            "loaded one network at a time (star_load_net; docs/embedded.md)."
        )
    lines += [
        "Arithmetic: docs/fixed_point.md -- exact integer, bit-identical to "
        "star._core.Int16Network.",
        "Needs: C99 or C++, <stdint.h>, <string.h>. No malloc, no Eigen"
        + ("; libm only for the kinematics (star_fk)." if fk else ", no libm."),
        "Flags: correct under -ffast-math; clean under -Wall -Wextra -Wpedantic -Wfloat-equal "
        "-Wconversion -Werror.",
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
    follow the P partitions' in that order (network key P + partition)."""
    text, _ = _render(
        networks,
        prefix=prefix,
        source=source,
        partitions=partitions,
        joint_limits=joint_limits,
        inner=inner,
        kinematics=kinematics,
        streamed=False,
    )
    return text


def render_streamed(
    networks: QuantizedNetwork | Sequence[QuantizedNetwork],
    *,
    prefix: str = "star",
    source: str | None = None,
    partitions: int | None = None,
    joint_limits: tuple[Sequence[float], Sequence[float]] | None = None,
    inner: Sequence[tuple[int, float]] = (),
    kinematics: tuple[Any, Any, Any] | None = None,
) -> tuple[str, bytes]:
    """The streamed form (star export --blob): a small header (selector, inference code,
    formats, the blob loader {p}_load_net; no weights) and the blob of all networks
    (BLOB_FORMAT), for external flash, an SD card or a file. Same arguments as
    render_header."""
    text, blob = _render(
        networks,
        prefix=prefix,
        source=source,
        partitions=partitions,
        joint_limits=joint_limits,
        inner=inner,
        kinematics=kinematics,
        streamed=True,
    )
    assert blob is not None
    return text, blob


#: The blob's layout (cpp/embedded/star_engine.c's "stream" section, docs/embedded.md).
BLOB_MAGIC = b"STARBLOB"
BLOB_VERSION = 1
BLOB_HEADER_BYTES = 32
BLOB_ENTRY_BYTES = 16


def _network_record(key: int, n: QuantizedNetwork) -> bytes:
    """One network of the blob: key, layer count, formats, layer descriptors, then every
    layer's weights and biases (int16, little-endian)."""
    fmts = n.formats()
    head = struct.pack("<IHBB", key, len(n.layers), n.input_frac, n.output_frac)
    descs, params = [], []
    last = len(n.layers) - 1
    for li, ((W, b), f) in enumerate(zip(n.layers, fmts, strict=True)):
        if not (-30 <= f.shift <= 60 and 0 <= f.bias_shift <= 45):
            raise ValueError(
                f"layer {li}: shift {f.shift} / bias shift {f.bias_shift} out of range"
            )
        descs.append(
            struct.pack(
                "<HHbbBB", W.shape[1], W.shape[0], f.shift, f.bias_shift, 0 if li == last else 1, 0
            )
        )
        params.append(np.asarray(W, dtype="<i2").tobytes() + np.asarray(b, dtype="<i2").tobytes())
    return head + b"".join(descs) + b"".join(params)


def blob_bytes(keys: Sequence[int], nets: Sequence[QuantizedNetwork]) -> tuple[bytes, int, int]:
    """The blob of `nets` (in slot order, with their keys): (bytes, blob id, largest record)."""
    records = [_network_record(k, n) for k, n in zip(keys, nets, strict=True)]
    at = BLOB_HEADER_BYTES + BLOB_ENTRY_BYTES * len(records)
    table, body = [], []
    for k, r in zip(keys, records, strict=True):
        table.append(struct.pack("<IIII", k, at, len(r), zlib.crc32(r)))
        pad = b"\0" * (-len(r) % 4)
        body.append(r + pad)
        at += len(r) + len(pad)
    tab = b"".join(table)
    blob_id = zlib.crc32(tab)
    biggest = max(len(r) for r in records)
    head = BLOB_MAGIC + struct.pack(
        "<IIIII", BLOB_VERSION, len(records), blob_id, BLOB_HEADER_BYTES, biggest
    )
    head += struct.pack("<I", zlib.crc32(head))
    return head + tab + b"".join(body), blob_id, biggest


def _c_double(x: float) -> str:
    """A double literal that is exact under any flags: the exact decimal value with an L
    suffix (so -fsingle-precision-constant cannot round it to float)."""
    x = float(x)
    if x == 0.0:
        return "-0.0" if math.copysign(1.0, x) < 0 else "0.0"
    text = str(Decimal(x))
    return text + ("" if ("." in text or "E" in text) else ".0") + "L"


def _render(
    networks: QuantizedNetwork | Sequence[QuantizedNetwork],
    *,
    prefix: str,
    source: str | None,
    partitions: int | None,
    joint_limits: tuple[Sequence[float], Sequence[float]] | None,
    inner: Sequence[tuple[int, float]],
    kinematics: tuple[Any, Any, Any] | None,
    streamed: bool,
) -> tuple[str, bytes | None]:
    from star import _core
    from star.kinematics.task_space import sector_directions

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
    max_layers = max(len(n.layers) for n in nets)
    direct = partitions if partitions is not None else len(nets)
    keys = list(range(direct)) + [direct + i for i, _ in inner]
    blob = blob_id = biggest = None
    if streamed:
        blob, blob_id, biggest = blob_bytes(keys, nets)
    out: list[str] = []
    out.append(
        "/*\n"
        + "".join(
            f" * {line}\n"
            for line in _banner_lines(
                source, nets, partitions, kinematics is not None, blob_id=blob_id
            )
        )
        + " */\n"
    )
    out.append(f"#ifndef {guard}\n#define {guard}\n\n#include <stdint.h>\n")
    out.append("#include <string.h> /* memcpy, memcmp: bit patterns, the blob's magic */\n")
    if kinematics is not None:
        out.append(f"#include <math.h> /* cos, sin: {p}_fk */\n")
    out.append('\n#ifdef __cplusplus\nextern "C" {\n#endif\n\n')
    out.append(code("config") + "\n")

    n0 = nets[0]
    stack_q = 4 * max_width + 160
    stack_f = stack_q + 2 * (n0.input_dim + n0.output_dim) + 96
    out.append(f"#define {P}_NUM_NETWORKS {len(nets)}\n")
    out.append(f"#define {P}_INPUT_DIM {n0.input_dim}\n#define {P}_OUTPUT_DIM {n0.output_dim}\n")
    out.append(f"#define {P}_MAX_WIDTH {max_width}\n#define {P}_MAX_LAYERS {max_layers}\n")
    out.append(f"#define {P}_TANH_IN_FRAC {TANH_IN_FRAC} /* hidden pre-activations: Q3.12 */\n")
    out.append(f"#define {P}_HIDDEN_FRAC {HIDDEN_FRAC} /* hidden activations: Q0.15 */\n")
    if len(nets) == 1:
        out.append(
            f"#define {P}_INPUT_FRAC {n0.input_frac}\n#define {P}_OUTPUT_FRAC {n0.output_frac}\n"
        )
        out.append(f"#define {P}_NUM_LAYERS {len(n0.layers)}\n")
    if partitions is not None:
        out.append(f"#define {P}_NUM_PARTITIONS {partitions}\n")
    out.append(
        f"/* networks of key k < {P}_NUM_DIRECT are at place k ({P.lower()}_network_slot) */\n"
        f"#define {P}_NUM_DIRECT {direct}\n"
    )
    out.append(
        f"/* Worst-case stack (bytes) of an int16 / a float inference (the selector and the\n"
        f" * blob loader need less): 4 {P}_MAX_WIDTH + 160, and 2 (inputs + outputs) + 96 more;\n"
        " * checked on x86-64 only: tests/test_embedded.py compiles with -Wstack-usage at this\n"
        " * bound at -O1, -O2 and -Os; other targets' frames may differ, so measure there). */\n"
        f"#define {P}_STACK_Q {stack_q}\n#define {P}_STACK_F {stack_f}\n"
    )
    if streamed:
        out.append(
            f"/* the blob this header reads (star export --blob): its id (CRC-32 of its table),\n"
            f" * the buffer a network needs ({p}_load_net: int16_t buf[{P}_NET_BUF_SIZE / 2]),\n"
            " * and its size */\n"
            f"#define {P}_BLOB_ID 0x{blob_id:08x}u\n#define {P}_NET_BUF_SIZE {biggest}u\n"
            f"#define {P}_BLOB_SIZE {len(blob or b'')}u\n"
        )
    out.append("\n")
    if joint_limits is not None:
        out.append(_limits_block(p, P, joint_limits, n0.output_dim) + code("clip") + "\n")
    if kinematics is not None:
        out.append(_fk_block(p, P, kinematics, n0.output_dim) + code("fk") + "\n")
    out.append(code("types") + "\n")
    # The shared data: defined (static, or once with P_SHARED_DATA), or declared.
    decls: list[str] = []
    out.append(f"#ifndef {P}_DECLARE_ONLY\n")
    if not streamed:
        out.append(_networks_block(p, P, nets))
        decls.append(f"extern const {p}_network_t {p}_networks[{P}_NUM_NETWORKS];\n")
    out.append(
        "/* tanh unit: C_k of segment s at [k][s], a degree-4 piecewise polynomial of a\n"
        ' * Q3.12 input, 16 segments of 0.5 (docs/fixed_point.md, "The tanh unit") */\n'
    )
    # The table of cpp/include/star/tanh_unit.hpp (the engine file holds none).
    out.append(_c_array2d(f"{p}_tanh_coef", _core.tanh_coefficients(), f"{P}_DATA", P))
    decls.append(f"extern const int16_t {p}_tanh_coef[5][16];\n")
    if partitions is not None:
        dirs = sector_directions(partitions)
        rows = ",\n".join(f"    {{{int(a)}, {int(b)}}}" for a, b in dirs)
        out.append(
            "/* the selector's sector boundaries: (sin, cos)(2 pi k / P) * 2^52\n"
            " * (star.kinematics.task_space.sector_directions) */\n"
            f"{P}_DATA const int64_t {p}_sector_dir[{P}_NUM_PARTITIONS][2] = {{\n{rows}\n}};\n"
        )
        decls.append(f"extern const int64_t {p}_sector_dir[{P}_NUM_PARTITIONS][2];\n")
    out.append("#else\n" + "".join(decls) + f"#endif /* {P}_DECLARE_ONLY */\n")
    out.append(_inner_block(p, P, inner))
    out.append("\n" + code("engine"))
    if streamed:
        out.append("\n" + code("stream"))
    else:
        out.append("\n" + code("tables"))
        if len(nets) == 1:
            out.append("\n" + code("single"))
    if partitions is not None:
        out.append("\n" + code("selector"))
        out.append("\n" + code("network_selector"))
    out.append('\n#ifdef __cplusplus\n} /* extern "C" */\n#endif\n\n')
    out.append(f"#endif /* {guard} */\n")
    return "".join(out), blob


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
            out.append(_c_array(f"{p}_n{k}_w{li}", W, P=P))
            out.append(_c_array(f"{p}_n{k}_b{li}", b, P=P))
        out.append(f"static const {p}_layer_t {p}_n{k}_layers[{len(n.layers)}] = {{\n")
        last = len(n.layers) - 1
        for li, (W, _b) in enumerate(n.layers):
            out.append(
                f"    {{{p}_n{k}_w{li}, {p}_n{k}_b{li}, {W.shape[1]}, {W.shape[0]}, "
                f"{P}_N{k}_L{li}_SHIFT, {P}_N{k}_L{li}_BIAS_SHIFT, {0 if li == last else 1}}},\n"
            )
        out.append("};\n\n")
    out.append(f"{P}_DATA const {p}_network_t {p}_networks[{P}_NUM_NETWORKS] = {{\n")
    for k, n in enumerate(nets):
        out.append(f"    {{{p}_n{k}_layers, {len(n.layers)}, {n.input_frac}, {n.output_frac}}},\n")
    out.append("};\n\n")
    return "".join(out)


def _inner_block(p: str, P: str, inner: Sequence[tuple[int, float]]) -> str:
    """The inner actors' table: partition and radius of each."""
    n = len(inner)
    parts = ", ".join(str(i) for i, _ in inner) or "0"
    radii = ", ".join(_c_double(r) for _, r in inner) or "0.0"
    return (
        f"\n#define {P}_NUM_INNER {n}\n"
        f"/* partitions with an inner actor (network key {P}_NUM_DIRECT + partition), and its\n"
        " * radius (m) */\n"
        f"static const int32_t {p}_inner_partition[{max(n, 1)}] = {{{parts}}};\n"
        f"static const double {p}_inner_r_xy[{max(n, 1)}] = {{{radii}}};\n"
    )


def _limits_block(p: str, P: str, limits: tuple[Sequence[float], Sequence[float]], n: int) -> str:
    lo, hi = (np.asarray(v, dtype=np.float64) for v in limits)
    if lo.shape != (n,) or hi.shape != (n,) or not np.all(lo < hi):
        raise ValueError(f"joint_limits must be (lo, hi) of {n} values with lo < hi each")

    def lit(x: float) -> str:
        t = f"{x:.9g}"
        return t + ("" if any(c in t for c in ".en") else ".0") + "f"

    def arr(v: np.ndarray) -> str:
        return ", ".join(lit(x) for x in v)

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
        return "{" + ", ".join(_c_double(x) for x in v) + "}"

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
    nets, source = _load_networks(network, calibration)
    text = render_header(
        nets if len(nets) > 1 else nets[0], prefix=prefix, source=source, partitions=partitions
    )
    return atomic_write_bytes(header, text.encode(), "--header")


def load_networks(network: Any, calibration: np.ndarray | None = None) -> list[QuantizedNetwork]:
    """The int16 networks of network file paths, QuantizedNetworks or float networks
    (quantised with `calibration`), as export_header takes them."""
    return _load_networks(network, calibration)[0]


def _load_networks(
    network: Any, calibration: np.ndarray | None
) -> tuple[list[QuantizedNetwork], str | None]:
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
    return nets, source
