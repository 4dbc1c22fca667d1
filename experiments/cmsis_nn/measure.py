"""CMSIS-NN beside STAR's int16 inference: instructions per inference and accuracy.

    python experiments/cmsis_nn/measure.py --cmsis-nn DIR --cmsis-core DIR
        [--pool P ...] [--cpu m4 m7] [--opt O2 Os] [--targets 2000] [--dir build/cmsis_nn]

CMSIS-NN is not part of this repository: DIR is a checkout of ARM-software/CMSIS-NN and
--cmsis-core one of ARM-software/CMSIS_6 (or CMSIS_5), whose CMSIS/Core/Include the
kernels need. README.md (this folder) says what is measured and how.

1. Quantisation, CMSIS-NN's int16 x int8 scheme (TFLite's 16x8): per-tensor symmetric
   int8 weights (scale max|W| / 127), int16 activations with zero point 0, int64 biases
   at the accumulator's scale, and per layer one multiplier / shift pair (TFLite's
   QuantizeMultiplier). The activations' scales are STAR's own (the same power-of-two
   formats: input, Q3.12 before tanh, Q0.15 after, the output's), so the difference to
   STAR is the int8 weights, CMSIS-NN's requantisation and its table tanh.
2. Instructions: partition 0's actor with arm_fully_connected_s16 per layer and
   arm_nn_activation_s16 (tanh) after the hidden ones (cmsis_driver.c), counted under
   QEMU as cpp/embedded/count_insns.py counts STAR's (the same driver start-up, the same
   202-instruction check of the method).
3. Accuracy: a NumPy emulation of those two kernels (checked equal to the real kernels'
   outputs under QEMU on 64 inputs per actor and core), run in the kinematic closed loop
   (star.learning.episode.rollout: infer, move by FK, again while farther than 5 mm, at
   most 15 inferences) on the whole task space (targets from uniform joint angles, the
   selector picking each task's actor), beside STAR's int16 (star._core) and fp32.
   Kinematic, not MuJoCo physics: labelled so.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "cpp" / "embedded"))
import count_insns  # noqa: E402

SOURCES = [
    "Source/FullyConnectedFunctions/arm_fully_connected_s16.c",
    "Source/NNSupportFunctions/arm_nn_vec_mat_mult_t_s16.c",
    "Source/ActivationFunctions/arm_nn_activation_s16.c",
    "Source/NNSupportFunctions/arm_nntables.c",
]


def quantize_multiplier(m: float) -> tuple[int, int]:
    """TFLite's QuantizeMultiplier: m = q 2^shift, q in [0.5, 1) as a Q31 integer."""
    if m <= 0:
        return 0, 0
    q, shift = np.frexp(m)
    qi = int(round(float(q) * (1 << 31)))
    if qi == 1 << 31:
        qi //= 2
        shift += 1
    return qi, int(shift)


def cmsis_layers(qnet: Any, layers: list[tuple[np.ndarray, np.ndarray]]) -> list[dict[str, Any]]:
    """The float actor `layers` in CMSIS-NN's 16x8 scheme, at the activation formats of
    STAR's int16 network `qnet` (star.hardware.quantize.QuantizedNetwork)."""
    out = []
    fmts = qnet.formats()
    for li, ((W, b), f) in enumerate(zip(layers, fmts, strict=True)):
        W = np.asarray(W, np.float64)
        s_w = float(np.max(np.abs(W))) / 127.0 or 1.0
        s_in, s_out = 2.0**-f.in_frac, 2.0**-f.out_frac
        w8 = np.clip(np.round(W / s_w), -127, 127).astype(np.int8)
        b64 = np.round(np.asarray(b, np.float64) / (s_in * s_w)).astype(np.int64)
        mult, shift = quantize_multiplier(s_in * s_w / s_out)
        out.append(dict(w=w8, b=b64, mult=mult, shift=shift, tanh=li + 1 < len(layers)))
    return out


def sigmoid_table(cmsis_nn: Path) -> np.ndarray:
    """CMSIS-NN's sigmoid_table_uint16 (256 entries), read from its arm_nntables.c."""
    text = (cmsis_nn / "Source/NNSupportFunctions/arm_nntables.c").read_text()
    body = text.split("sigmoid_table_uint16[256] = {", 1)[1].split("}", 1)[0]
    vals = [int(v, 0) for v in re.findall(r"0x[0-9a-fA-F]+|\d+", body)]
    assert len(vals) == 256, len(vals)
    return np.array(vals, np.int64)


def fc_s16(L: dict[str, Any], x: np.ndarray) -> np.ndarray:
    """arm_fully_connected_s16 (arm_nn_vec_mat_mult_t_s16 + arm_nn_requantize_s64)."""
    acc = x.astype(np.int64) @ L["w"].astype(np.int64).T + L["b"]
    red = (L["mult"] + (1 << 15)) >> 16 if L["mult"] < 0x7FFF0000 else 0x7FFF  # REDUCE_MULTIPLIER
    v = acc * red  # int64, as the C (no overflow here: |acc| < 2^40)
    r = (v >> (14 - L["shift"])).astype(np.int64)
    r = ((r + 2**31) % 2**32 - 2**31).astype(np.int64)  # the C's int32 truncation
    r = (r + 1) >> 1
    return np.clip(r, -32768, 32767)


def tanh_s16(x: np.ndarray, table: np.ndarray) -> np.ndarray:
    """arm_nn_activation_s16(..., left_shift 0, ARM_TANH)."""
    d = x.astype(np.int64) * 3
    a = np.abs(d)
    uh = a >> 8
    sat = uh >= 255
    uhc = np.minimum(uh, 254)
    ua, ub = table[uhc], table[uhc + 1]
    res = np.where(sat, 0xFFFF << 8, (ua << 8) + (a & 0xFF) * (ub - ua)) & 0xFFFFFFFF
    pos = (res - (1 << 23) + (1 << 7)) & 0xFFFFFFFF
    neg = (-res + (1 << 23) + (1 << 7) - 1) & 0xFFFFFFFF
    r = np.where(d >= 0, pos, neg) >> 8
    return ((r + 2**15) % 2**16 - 2**15).astype(np.int64)  # the (int16_t) cast


def forward_cmsis(cl: list[dict[str, Any]], xq: np.ndarray, table: np.ndarray) -> np.ndarray:
    h = np.asarray(xq, np.int64)
    for L in cl:
        h = fc_s16(L, h)
        if L["tanh"]:
            h = tanh_s16(h, table)
    return h


def write_net_header(cl: list[dict[str, Any]], xs: np.ndarray, path: Path) -> None:
    def arr(a: np.ndarray) -> str:
        return ", ".join(str(int(v)) for v in np.asarray(a).ravel())

    out = ["#include <stdint.h>", ""]
    out.append("typedef struct { const int8_t *w; const int64_t *b; int32_t in, out;")
    out.append("  int32_t multiplier, shift, tanh; } cmsis_layer_t;")
    for i, L in enumerate(cl):
        out.append(f"static const int8_t cmsis_w{i}[] = {{{arr(L['w'])}}};")
        out.append(f"static const int64_t cmsis_b{i}[] = {{{arr(L['b'])}}};")
    rows = [
        f"{{cmsis_w{i}, cmsis_b{i}, {L['w'].shape[1]}, {L['w'].shape[0]}, {L['mult']}, "
        f"{L['shift']}, {int(L['tanh'])}}}"
        for i, L in enumerate(cl)
    ]
    out.append(f"static const cmsis_layer_t cmsis_layers[] = {{{', '.join(rows)}}};")
    out.append(f"#define CMSIS_NUM_LAYERS {len(cl)}")
    out.append(f"#define CMSIS_MAX_WIDTH {max(L['w'].shape[0] for L in cl)}")
    out.append(f"#define CMSIS_INPUT_DIM {cl[0]['w'].shape[1]}")
    out.append(f"#define CMSIS_OUTPUT_DIM {cl[-1]['w'].shape[0]}")
    out.append(f"#define CMSIS_NUM_X {len(xs)}")
    out.append("#define CMSIS_X " + ", ".join("{" + arr(x) + "}" for x in xs))
    path.write_text("\n".join(out) + "\n")


def actor(pool_name: str, key: int) -> tuple[Any, list[Any], Any]:
    """(STAR's QuantizedNetwork, the float layers, the robot) of a pool's actor `key`."""
    from star.catalog import resolve_pool
    from star.hardware.quantize import quantize
    from star.learning.envs import calibration_observations
    from star.pool import WeightPool

    pool = WeightPool.load(resolve_pool(pool_name), check_model=False)
    robot = pool.robot()
    layers = pool.actor(key)
    return quantize(layers, calibration_observations(robot)), layers, robot


def count_cmsis(a: argparse.Namespace, pool_name: str, core: str, opt: str) -> int:
    """Instructions of one CMSIS-NN inference of the pool's partition 0 actor; checks the
    emulation against the kernels' outputs on 64 inputs (the first the count's input)."""
    from star.hardware.quantize import quantize_input_reference

    qnet, layers, robot = actor(pool_name, 0)
    cl = cmsis_layers(qnet, layers)
    x0, _ = count_insns.actor_input(pool_name)
    rng = np.random.default_rng(1)
    from star.learning.envs import calibration_observations

    obs = calibration_observations(robot)[rng.choice(512, 63, replace=False)]
    xs = np.vstack([x0[None], quantize_input_reference(obs.astype(np.float64), qnet.input_frac)])
    d = a.dir / pool_name
    d.mkdir(parents=True, exist_ok=True)
    write_net_header(cl, xs, d / "cmsis_net.h")
    elf = d / f"cmsis-{core}-{opt}.elf"
    inc = [f"-I{d}", f"-I{a.cmsis_nn / 'Include'}", f"-I{a.cmsis_core / 'CMSIS/Core/Include'}"]
    srcs = [Path(__file__).parent / "cmsis_driver.c", *(a.cmsis_nn / s for s in SOURCES)]
    count_insns.build_elf(core, opt, srcs, elf, inc)
    (calib, n), text = count_insns.trace_count(elf, core, ["star_calib", "cmsis_bench"])
    if calib != 202:
        raise SystemExit(f"{elf}: the 202-instruction loop counted {calib}")
    got = np.array([[int(v) for v in ln.split()[1:]] for ln in text.split("\n") if ln[:1] == "y"])
    want = forward_cmsis(cl, xs, sigmoid_table(a.cmsis_nn))
    if not np.array_equal(got, want):
        raise SystemExit(f"{elf}: the emulation differs from CMSIS-NN on {np.sum(got != want)}")
    return n


def accuracy(a: argparse.Namespace, pool_name: str) -> dict[str, dict[str, float]]:
    """Kinematic closed-loop success (5 mm, at most 15 inferences) and final distances on
    a.targets whole-task-space targets, fp32 / STAR int16 / CMSIS-NN int8."""
    from star import _core
    from star.catalog import resolve_pool
    from star.hardware.quantize import quantize, quantize_input_reference
    from star.learning.envs import calibration_observations, observation
    from star.learning.episode import rollout
    from star.pool import WeightPool, layers_forward

    pool = WeightPool.load(resolve_pool(pool_name), check_model=False)
    robot = pool.robot()
    calib = calibration_observations(robot)
    table = sigmoid_table(a.cmsis_nn)
    rng = np.random.default_rng([2024, 98])  # star eval's whole-space draw
    tar, _ = robot.sample_reachable(a.targets, rng)
    starts = robot.sample_q(a.targets, rng)
    keys = np.atleast_1d(pool.select(tar))
    nets: dict[int, tuple[Any, Any, Any, list[dict[str, Any]]]] = {}
    for k in np.unique(keys):
        layers = pool.actor(int(k))
        q = quantize(layers, calib)
        nets[int(k)] = (layers, _core.Int16Network(*_core_args(q)), q, cmsis_layers(q, layers))

    def step_for(kind: str):
        def step(qs: np.ndarray, ps: np.ndarray, ts: np.ndarray) -> np.ndarray:
            obs = observation(qs, ps, ts)
            ks = np.atleast_1d(pool.select(ts))
            out = np.empty_like(qs)
            for k in np.unique(ks):
                rows = ks == k
                layers, core, qn, cl = nets[int(k)]
                o = obs[rows]
                if kind == "fp32":
                    y = layers_forward(layers, o)
                elif kind == "int16":
                    y = np.asarray(core.forward(o.astype(np.float32)), np.float64)
                else:
                    xq = quantize_input_reference(
                        o.astype(np.float32).astype(np.float64), qn.input_frac
                    )
                    y = forward_cmsis(cl, xq, table) * 2.0**-qn.output_frac
                out[rows] = y
            return robot.clip_q(out)

        return step

    res = {}
    for kind in ("fp32", "int16", "cmsis-int8"):
        _, dist, _ = rollout(step_for(kind), robot.fk, starts, tar, 15, 0.005, infer_first=True)
        res[kind] = {
            "success": float(np.mean(dist <= 0.005)),
            "median_mm": float(np.median(dist) * 1e3),
            "p95_mm": float(np.percentile(dist, 95) * 1e3),
        }
    return res


def _core_args(q: Any) -> list[Any]:
    return [list(q.layers), list(q.weight_frac), list(q.bias_frac), q.input_frac, q.output_frac]


def _main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cmsis-nn", type=Path, required=True)
    ap.add_argument("--cmsis-core", type=Path, required=True)
    ap.add_argument("--pool", nargs="+", default=count_insns.POOLS)
    ap.add_argument("--cpu", nargs="+", default=["m4", "m7"])
    ap.add_argument("--opt", nargs="+", default=["O2", "Os"])
    ap.add_argument("--targets", type=int, default=2000)
    ap.add_argument("--dir", type=Path, default=Path("build/cmsis_nn"))
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument("--skip-counts", action="store_true")
    a = ap.parse_args(argv)
    if not a.skip_counts:
        print("| actor | core | opt | CMSIS-NN s16 (int8 weights) |")
        print("|---|---|---|---|")
        for pool in a.pool:
            for core in a.cpu:
                for opt in a.opt:
                    n = count_cmsis(a, pool, core, opt)
                    print(f"| {pool} | {core} | -{opt} | {n:,} |", flush=True)
    if not a.skip_accuracy:
        print(
            f"\nkinematic closed loop, {a.targets} whole-task-space targets, 5 mm, <= 15 inferences"
        )
        print("| actor | arithmetic | success | median mm | p95 mm |")
        print("|---|---|---|---|---|")
        for pool in a.pool:
            for kind, r in accuracy(a, pool).items():
                print(
                    f"| {pool} | {kind} | {r['success']:.4f} | {r['median_mm']:.2f} | "
                    f"{r['p95_mm']:.2f} |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
