"""fp32-vs-int16 output error of random actors (until trained ones exist).

    python experiments/scripts/quantization_error.py

Random actors of the paper's shape (n + 7 -> 4 x [K] -> n, weights N(0, 1/in),
biases N(0, 0.1)), quantised by star.hardware.quantize.quantize on 4096 calibration
inputs drawn uniformly from [-pi, pi] per coordinate, then evaluated on 20000
fresh inputs from the same range. The float side is the float32 weights in
float64 arithmetic; the int16 side is the exact integer network (bit-identical
to star._core and the exported C header). For a trained actor call
star.hardware.quantize.quantization_error(actor, observations) instead.
"""

from __future__ import annotations

import numpy as np

from star.hardware.quantize import quantization_error, quantize

CASES = [
    ("Panda, 16 KB int16", 7, 48),
    ("DRV90L, 8 KB int16", 6, 33),
    ("Panda, 1 MB int16", 7, 413),
]


def main() -> int:
    rng = np.random.default_rng(0)
    print(
        "| actor | K | input format | output format | max abs error | rms error "
        "| max error (output LSB) |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, dof, K in CASES:
        dims = [dof + 7] + [K] * 4 + [dof]
        layers = [
            (
                rng.normal(0, 1 / np.sqrt(i), (o, i)).astype(np.float32),
                rng.normal(0, 0.1, o).astype(np.float32),
            )
            for i, o in zip(dims[:-1], dims[1:], strict=True)
        ]
        calib = rng.uniform(-np.pi, np.pi, (4096, dims[0]))
        test = rng.uniform(-np.pi, np.pi, (20000, dims[0]))
        q = quantize(layers, calib)
        e = quantization_error(layers, test, q)
        print(
            f"| {name} | {K} | Q{15 - q.input_frac}.{q.input_frac} | "
            f"Q{15 - q.output_frac}.{q.output_frac} | {e['max_abs']:.2e} | {e['rms']:.2e} | "
            f"{e['max_abs_in_lsb']:.1f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
