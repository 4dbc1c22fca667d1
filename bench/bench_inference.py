"""Inference speed of STAR's actor on this CPU: C++ int16 and fp32, onnxruntime, torch, NumPy.

    python bench/bench_inference.py            # ~1 minute, prints a Markdown table
    python bench/bench_inference.py --quick    # fewer repeats

For actors of about 4 KB, 16 KB, 32 KB and 1 MB (int16 bytes, paper IV-A shape:
14 -> 4 x [K] -> 7, K from star.hardware.sizing for the Panda's 7 joints) it measures,
on one set of random weights per size:

- single call: one (14,) float32 observation per Python call, seconds per call
  (the mean over a loop of calls; best and median over repeats);
- batched: one call on N observations, inferences per second (best, median),
  on one thread and, for the C++ core and onnxruntime, on all of them.

Batched repeats are paired: each repeat times every backend once, in turn, so
a STAR / onnxruntime ratio is taken within one repeat and the printed ratio is
the median over repeats (robust to other work on a shared machine). The
single-call goals are judged on the best repeat (timeit's convention).

Backends: star._core.Int16Network.forward (float in, exact int16 arithmetic,
float out), the same through Accelerator.infer (adds the emulator's report),
star._core.Fp32Network.forward, torch (nn.Sequential, no_grad, float32, one
thread, like the C++ core), NumPy (float32 matmul + np.tanh) and, with the
optional `bench` extra, onnxruntime (the same actor as Gemm + Tanh nodes, CPU
provider, all graph optimisations); then the STAR / onnxruntime ratios.

The integer multiply-add bound: star._core.mac_rate_probe measures the peak
rate of the int16 multiply-add instruction the kernels use (vpdpwssd or
vpmaddwd + vpaddd on 256-bit vectors), 10 independent accumulator chains in
registers, int32 wrap-around accumulation, no loads. No kernel computing exact
int16 layers can beat it (STAR's exact kernels also add their int32 lanes into a
running sum that cannot overflow after every chunk of features whose weights could
otherwise overflow them, and requantise and take the tanh of every activation).
"batched / bound" is the C++ int16 batched MAC rate divided by that peak;
the goal is >= 1/4. NumPy's int32 matmul rate is printed for comparison.

Kernels: the C++ core carries one set of kernels per instruction set (scalar, avx2,
avxvnni, avx512, avx512vnni; cpp/include/star/simd.hpp) and runs the best this CPU supports
(`star info --cpu`; STAR_KERNEL=name forces one). The rows above use that one; the last
table times the batched int16 and fp32 forward of every kernel this CPU runs, each right
after an onnxruntime call of its own within the same repeats (adjacent pairs, the most
robust to other work on a shared machine), and prints STAR / onnxruntime per kernel side
by side (`--kernels avx2,avx512vnni` picks some).

The machine may be shared: the load average before and after is printed.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from star import _core
from star.hardware.accelerator import make_accelerator
from star.hardware.quantize import quantize
from star.hardware.sizing import actor_bytes, max_hidden_width

DOF = 7
SIZES = [("4 KB", 4 * 1024), ("16 KB", 16 * 1024), ("32 KB", 32 * 1024), ("1 MB", 1024 * 1024)]


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def loadavg() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "n/a"


def per_call(fn, x, calls: int, repeats: int) -> tuple[float, float]:
    """(best, median) over repeats of the mean seconds per call of fn(x)."""
    fn(x)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn(x)
        times.append((time.perf_counter() - t0) / calls)
    return min(times), statistics.median(times)


def paired_rates(batch: dict, repeats: int) -> dict[str, list[float]]:
    """Inferences per second of each batched backend, timed in turn within each repeat."""
    rates: dict[str, list[float]] = {name: [] for name in batch}
    for fn, X in batch.values():
        fn(X[:8])
    for _ in range(repeats):
        for name, (fn, X) in batch.items():
            t0 = time.perf_counter()
            fn(X)
            rates[name].append(len(X) / (time.perf_counter() - t0))
    return rates


def numpy_int_matmul_rate(seconds: float = 0.3) -> float:
    rng = np.random.default_rng(0)
    a = rng.integers(-32768, 32767, (2048, 256)).astype(np.int32)
    b = rng.integers(-32767, 32767, (256, 256)).astype(np.int32)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a @ b
        n += 1
    return n * 2048 * 256 * 256 / (time.perf_counter() - t0)


def make_actor(rng, K):
    dims = [DOF + 7] + [K] * 4 + [DOF]
    return [
        (
            rng.normal(0, 1.0 / np.sqrt(i), (o, i)).astype(np.float32),
            rng.normal(0, 0.1, o).astype(np.float32),
        )
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]


def torch_model(layers):
    import torch

    mods = []
    for li, (W, b) in enumerate(layers):
        lin = torch.nn.Linear(W.shape[1], W.shape[0])
        with torch.no_grad():
            lin.weight.copy_(torch.from_numpy(W))
            lin.bias.copy_(torch.from_numpy(b))
        mods.append(lin)
        if li < len(layers) - 1:
            mods.append(torch.nn.Tanh())
    return torch.nn.Sequential(*mods).eval()


def onnx_runner(layers, threads: int = 1):
    """onnxruntime (CPU provider, `threads` threads (0: its default, all cores, not spinning
    between calls), all graph optimisations) on the same actor built as Gemm + Tanh nodes,
    or None without the optional `bench` extra."""
    try:
        import onnxruntime as ort
        from onnx import TensorProto, helper, numpy_helper
    except ImportError:
        return None
    nodes, inits, a = [], [], "x"
    for li, (W, b) in enumerate(layers):
        inits += [numpy_helper.from_array(W, f"W{li}"), numpy_helper.from_array(b, f"b{li}")]
        nodes.append(helper.make_node("Gemm", [a, f"W{li}", f"b{li}"], [f"z{li}"], transB=1))
        a = f"z{li}"
        if li < len(layers) - 1:
            nodes.append(helper.make_node("Tanh", [a], [f"h{li}"]))
            a = f"h{li}"
    graph = helper.make_graph(
        nodes,
        "actor",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, layers[0][0].shape[1]])],
        [helper.make_tensor_value_info(a, TensorProto.FLOAT, [None, layers[-1][0].shape[0]])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads != 1:
        # Its pool's threads otherwise spin on after a call and slow down whatever is timed
        # next on a 2-core machine (the next repeat's first backend).
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    sess = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    out = a

    def run(x):
        return sess.run([out], {"x": x})[0]

    return run


def numpy_forward(layers):
    Ws = [(W.T.copy(), b) for W, b in layers]

    def f(x):
        a = x
        for li, (Wt, b) in enumerate(Ws):
            a = a @ Wt + b
            if li < len(Ws) - 1:
                a = np.tanh(a)
        return a

    return f


ALL = "all threads"


def kernel_call(fn, kernel: str):
    """fn run with the given kernel (star._core.set_kernel), then the default restored."""
    default = _core.kernel()

    def run(x):
        _core.set_kernel(kernel)
        try:
            return fn(x)
        finally:
            _core.set_kernel(default)

    return run


def measure_size(rng, budget: int, repeats: int, kernels: list[str]) -> list[dict]:
    """Every backend on one random actor of about `budget` int16 bytes."""
    import torch

    K = max_hidden_width(budget, DOF, "int16")
    layers = make_actor(rng, K)
    macs = sum(W.size for W, _ in layers)
    obs = rng.uniform(-2.0, 2.0, (4096, DOF + 7)).astype(np.float32)
    q = quantize(layers, obs).to_core()
    f = _core.Fp32Network(layers)
    acc = make_accelerator("star-paper")
    model = torch_model(layers)
    n_batch = 65536 if macs < 20000 else 4096
    X = rng.uniform(-2.0, 2.0, (n_batch, DOF + 7)).astype(np.float32)
    calls = max(200, min(20000, int(2e7 / macs)))

    def torch_call(x):
        with torch.no_grad():
            return model(x)

    # name: (single-call function, its input, batched function, its input)
    backends = {
        "C++ int16": (q.forward, X[0], q.forward, X),
        "C++ int16 + emulator": (lambda x: acc.infer(q, x), X[0], lambda x: acc.infer(q, x), X),
        "C++ fp32": (f.forward, X[0], f.forward, X),
        f"C++ int16, {ALL}": (None, None, lambda x: q.forward(x, threads=0), X),
        f"C++ fp32, {ALL}": (None, None, lambda x: f.forward(x, threads=0), X),
        "torch fp32": (torch_call, torch.from_numpy(X[:1]), torch_call, torch.from_numpy(X)),
        "NumPy fp32": (numpy_forward(layers), X[0], numpy_forward(layers), X),
    }
    for threads, name in ((1, "onnxruntime fp32"), (0, f"onnxruntime fp32, {ALL}")):
        run = onnx_runner(layers, threads)
        if run is not None:
            backends[name] = (run if threads == 1 else None, X[:1], run, X)
    run1 = onnx_runner(layers, 1)
    for k in kernels:  # every kernel, batched, each next to an onnxruntime call of its own
        backends[f"onnxruntime fp32 [{k}]"] = (None, None, run1, X)
        backends[f"C++ int16 [{k}]"] = (None, None, kernel_call(q.forward, k), X)
        backends[f"C++ fp32 [{k}]"] = (None, None, kernel_call(f.forward, k), X)
    rates = paired_rates({k: (v[2], v[3]) for k, v in backends.items()}, repeats)
    out = []
    for name, (single, x1, _, _) in backends.items():
        out.append(
            {
                "K": K,
                "bytes": actor_bytes(DOF, K, "int16"),
                "macs": macs,
                "backend": name,
                "single": per_call(single, x1, calls, repeats) if single is not None else None,
                "rates": rates[name],
            }
        )
    return out


def print_table(res: dict, peak: float) -> None:
    print(
        "| actor | K | int16 bytes | MACs | backend | single call, us: best (median) "
        "| batched, inferences/s: best (median) | batched GMAC/s | batched / int16 peak |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for label, rows in res.items():
        for r in rows:
            if r["backend"].endswith("]"):  # the per-kernel rows: print_kernel_table
                continue
            rb, rm = max(r["rates"]), statistics.median(r["rates"])
            t = r["single"]
            single = f"{t[0] * 1e6:.2f} ({t[1] * 1e6:.2f})" if t else ""
            gmac = rb * r["macs"] / 1e9
            frac = f"1/{peak / (rb * r['macs']):.1f}" if r["backend"] == "C++ int16" else ""
            print(
                f"| {label} | {r['K']} | {r['bytes']} | {r['macs']} | {r['backend']} | "
                f"{single} | {rb:,.0f} ({rm:,.0f}) | {gmac:.2f} | {frac} |"
            )


def single_call_breakdown(rng, repeats: int) -> None:
    """Where a single call's time goes: the same call on a 1 -> 1 network (the binding:
    argument parsing, the input array check, the output allocation), the 16 KB actor
    with float32 input and with float64 input (converted on the way in)."""
    K = max_hidden_width(16 * 1024, DOF, "int16")
    layers = make_actor(rng, K)
    x = rng.uniform(-2.0, 2.0, (512, DOF + 7)).astype(np.float32)
    tiny = [(np.ones((1, 1), np.float32), np.zeros(1, np.float32))]
    nets = {
        "fp32": (_core.Fp32Network(tiny), _core.Fp32Network(layers)),
        "int16": (quantize(tiny, x[:, :1]).to_core(), quantize(layers, x).to_core()),
    }
    print("\nSingle call, where the time goes (us, best of repeats):")
    print("| precision | 1 -> 1 network (binding) | 16 KB actor | 16 KB, float64 input |")
    print("|---|---|---|---|")
    for name, (t, big) in nets.items():
        b = per_call(t.forward, x[0, :1], 20000, repeats)[0]
        a = per_call(big.forward, x[0], 20000, repeats)[0]
        a64 = per_call(big.forward, x[0].astype(np.float64), 20000, repeats)[0]
        print(f"| {name} | {b * 1e6:.2f} | {a * 1e6:.2f} | {a64 * 1e6:.2f} |")


def print_onnx_ratios(res: dict, get) -> None:
    """STAR / onnxruntime, batched (median of paired repeats) and single call (best)."""
    print(
        "\nSTAR / onnxruntime (CPU provider; > 1 = STAR faster; batched: median over "
        "paired repeats, single call: best repeats):"
    )
    for label, _ in SIZES:
        cells = []
        for threads in ("", f", {ALL}"):
            o = get(label, "onnxruntime fp32" + threads)
            for backend in ("C++ fp32", "C++ int16"):
                r = get(label, backend + threads)
                ratio = statistics.median(
                    a / b for a, b in zip(r["rates"], o["rates"], strict=True)
                )
                cells.append(f"{backend}{threads} batched {ratio:.2f}x")
        o1 = get(label, "onnxruntime fp32")
        for backend in ("C++ fp32", "C++ int16"):
            r = get(label, backend)
            cells.append(f"{backend} single call {o1['single'][0] / r['single'][0]:.1f}x")
        print(f"- {label}: " + "; ".join(cells))


def paired_ratio(r: dict, o: dict) -> float:
    return statistics.median(a / b for a, b in zip(r["rates"], o["rates"], strict=True))


def print_kernel_table(res: dict, get, kernels: list[str], repeats: int) -> None:
    """STAR / onnxruntime, batched, 1 thread, for every kernel side by side."""
    print(
        f"\nSTAR / onnxruntime per kernel (batched, 1 thread each, median of {repeats} paired "
        f"repeats; > 1 = STAR faster; default kernel: {_core.kernel()}):"
    )
    head = " | ".join(f"{k} int16 | {k} fp32" for k in kernels)
    print(f"| actor | K | {head} |")
    print("|---|---|" + "---|" * (2 * len(kernels)))
    for label, _ in SIZES:
        cells = []
        for k in kernels:
            o = get(label, f"onnxruntime fp32 [{k}]")  # timed just before the kernel's calls
            for p in ("int16", "fp32"):
                cells.append(f"{paired_ratio(get(label, f'C++ {p} [{k}]'), o):.2f}x")
        print(f"| {label} | {o['K']} | " + " | ".join(cells) + " |")
    k = _core.kernel()
    if k in kernels:
        print(f"\nGoals, kernel {k} (batched, 1 thread: int16 >= 1.5x, fp32 >= 1.0x onnxruntime):")
        for label, _ in SIZES:
            o = get(label, f"onnxruntime fp32 [{k}]")
            ri = paired_ratio(get(label, f"C++ int16 [{k}]"), o)
            rf = paired_ratio(get(label, f"C++ fp32 [{k}]"), o)
            print(
                f"- {label}: int16 {ri:.2f}x ({'met' if ri >= 1.5 else 'NOT met'}), "
                f"fp32 {rf:.2f}x ({'met' if rf >= 1.0 else 'NOT met'})"
            )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (noisier)")
    ap.add_argument(
        "--kernels",
        default=None,
        help="comma-separated kernels for the per-kernel table (default: every one this CPU "
        f"runs: {', '.join(_core.kernels_supported())})",
    )
    args = ap.parse_args(argv)
    repeats = 3 if args.quick else 9
    kernels = _core.kernels_supported() if args.kernels is None else args.kernels.split(",")
    for k in kernels:
        if k not in _core.kernels_supported():
            ap.error(f"--kernels: {k!r} is not one this CPU runs ({_core.kernels_supported()})")

    import torch

    torch.set_num_threads(1)
    print(
        f"CPU: {cpu_name()}, {os.cpu_count()} logical CPUs; kernel: {_core.kernel()} "
        f"(this CPU runs {', '.join(_core.kernels_supported())}; STAR_KERNEL forces one)"
    )
    print(
        f"torch {torch.__version__} (1 thread), numpy {np.__version__}; "
        f"load average before: {loadavg()}"
    )
    peak = max(_core.mac_rate_probe(0.2) for _ in range(3))
    np_int = numpy_int_matmul_rate()
    print(
        "int16 multiply-add peak (mac_rate_probe: registers, int32 wrap-around): "
        f"{peak / 1e9:.1f} GMAC/s; NumPy int32 matmul: {np_int / 1e9:.2f} GMAC/s\n"
    )

    rng = np.random.default_rng(0)
    has_ort = onnx_runner(make_actor(np.random.default_rng(1), 2), 1) is not None
    res = {
        label: measure_size(rng, budget, repeats, kernels if has_ort else [])
        for label, budget in SIZES
    }
    print_table(res, peak)
    single_call_breakdown(rng, repeats)

    def get(label, backend):
        return next(r for r in res[label] if r["backend"] == backend)

    t_int = get("16 KB", "C++ int16")["single"][0]
    t_f = get("16 KB", "C++ fp32")["single"][0]
    t_torch = get("16 KB", "torch fp32")["single"][0]
    print("\nGoals (best repeats):")
    print(
        f"- 16 KB single call from Python, C++ int16: {t_int * 1e6:.2f} us, C++ fp32: "
        f"{t_f * 1e6:.2f} us (goal <= 2 us): {'met' if max(t_int, t_f) <= 2e-6 else 'NOT met'}"
    )
    print(
        f"- vs a single-sample torch forward ({t_torch * 1e6:.1f} us): "
        f"int16 {t_torch / t_int:.0f}x, "
        f"fp32 {t_torch / t_f:.0f}x faster (goal >= 20x): "
        f"{'met' if t_torch / max(t_int, t_f) >= 20 else 'NOT met'}"
    )
    for label, _ in SIZES:
        rate = max(get(label, "C++ int16")["rates"]) * get(label, "C++ int16")["macs"]
        print(
            f"- {label} batched int16: {rate / 1e9:.1f} GMAC/s = 1/{peak / rate:.1f} of the "
            f"{peak / 1e9:.0f} GMAC/s peak (goal: within 4x): "
            f"{'met' if peak / rate <= 4 else 'NOT met'}"
        )
    if has_ort:
        print_onnx_ratios(res, get)
        print_kernel_table(res, get, kernels, repeats)
    else:
        print("\n(onnxruntime not installed: pip install -e '.[bench]' adds the comparison)")
    print(f"\nload average after: {loadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
