"""Batched int16 / fp32 / onnxruntime rates on bench_inference.py's actors, best of many
short interleaved calls (steadier than the bench's medians on a shared machine).

    python experiments/kernels/batched_ratios.py [--repeats 30] [--core PATH.so]

--core loads another build of star._core (say, a copy of an older commit's extension)
instead of the installed one, so two builds can be run one after the other and compared.
Needs the `bench` extra (onnxruntime).
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np


def load_core(path: str) -> None:
    """Make `star._core` the extension at `path` (before anything imports it)."""
    import star

    spec = importlib.util.spec_from_file_location("star._core", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"--core {path}: not a loadable extension module")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules["star._core"] = mod
    star._core = mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=30, help="calls per backend (best is kept)")
    ap.add_argument("--core", help="path of another star._core build to use")
    args = ap.parse_args()
    if args.core:
        load_core(args.core)
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_inference import DOF, SIZES, make_actor, onnx_runner
    from star import _core
    from star.hardware.quantize import quantize
    from star.hardware.sizing import max_hidden_width

    rng = np.random.default_rng(0)
    for label, budget in SIZES:
        K = max_hidden_width(budget, DOF, "int16")
        layers = make_actor(rng, K)
        obs = rng.uniform(-2.0, 2.0, (4096, DOF + 7)).astype(np.float32)
        fns = {
            "int16": quantize(layers, obs).to_core().forward,
            "fp32": _core.Fp32Network(layers).forward,
            "onnx": onnx_runner(layers, 1),
        }
        if fns["onnx"] is None:
            raise SystemExit("needs onnxruntime: pip install '.[bench]'")
        n = 4096 if K < 100 else 256
        X = rng.uniform(-2.0, 2.0, (n, DOF + 7)).astype(np.float32)
        best = dict.fromkeys(fns, 0.0)  # inferences per second
        for _ in range(args.repeats):
            for name, fn in fns.items():
                t = time.perf_counter()
                fn(X)
                best[name] = max(best[name], n / (time.perf_counter() - t))
        print(
            f"{label:6s} K={K:3d}  int16 {best['int16'] / 1e6:.3f} M/s  fp32 "
            f"{best['fp32'] / 1e6:.3f}  onnx {best['onnx'] / 1e6:.3f}  "
            f"int16/fp32 {best['int16'] / best['fp32']:.2f}  "
            f"int16/onnx {best['int16'] / best['onnx']:.2f}  "
            f"fp32/onnx {best['fp32'] / best['onnx']:.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
