"""The kernels chosen at run time (cpp/include/star/simd.hpp): every kernel this CPU runs,
the scalar one included, is bit-exact with the NumPy int16 reference and agrees with the
float64 reference to the fp32 tolerance; STAR_KERNEL, set_kernel and their errors."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from star import _core
from star.hardware import quantize as Q

KERNELS = _core.kernels_supported()


@pytest.fixture(params=KERNELS)
def kernel(request):
    """Runs the test with each kernel this CPU supports, then restores the default."""
    before = _core.kernel()
    _core.set_kernel(request.param)
    yield request.param
    _core.set_kernel(before)


def random_actor(rng, dims, scale=2.0, bias=0.2):
    return [
        (
            rng.normal(0.0, scale / np.sqrt(i), (o, i)).astype(np.float32),
            rng.normal(0.0, bias, o).astype(np.float32),
        )
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]


SHAPES = [
    [14, 48, 48, 48, 48, 7],  # Panda actor, 16 KB int16
    [13, 21, 21, 21, 21, 6],  # DRV90L actor, ~4 KB
    [14, 69, 69, 69, 69, 7],  # 32 KB
    [3, 5, 2],
    [1, 1],
    [16, 9, 17, 1],
    [20, 300, 7],  # several int32 chunks per row
    [33, 40, 17],  # odd input; 17 outputs (8 + 8 + 1)
    [18, 12, 10],
]


def test_the_kernel_lists():
    assert _core.kernels() == ["scalar", "avx2", "avxvnni", "avx512", "avx512vnni", "neon"]
    assert KERNELS[0] == "scalar" and set(KERNELS) <= set(_core.kernels())
    assert _core.best_kernel() == KERNELS[-1]
    assert _core.simd_kernel() == _core.kernel()
    if os.environ.get("STAR_KERNEL") is None:
        assert _core.kernel() == _core.best_kernel()
    f = _core.cpu_features()
    assert ("avx512vnni" in KERNELS) == (f["avx512vnni"] and f["avx512bw"] and f["os_zmm"])
    assert ("avxvnni" in KERNELS) == (f["avxvnni"] and f["avx2"] and f["os_ymm"])


def test_set_kernel_refuses_unknown_and_unsupported():
    before = _core.kernel()
    with pytest.raises(ValueError, match=r"no kernel 'sse9'; the kernels are scalar, avx2"):
        _core.set_kernel("sse9")
    for k in _core.kernels():
        if k not in KERNELS:
            with pytest.raises(ValueError, match="this CPU does not run kernel"):
                _core.set_kernel(k)
    assert _core.kernel() == before


@pytest.mark.parametrize("value", ["bogus", "AVX2", "scalar"])
def test_star_kernel_environment_variable(value):
    env = dict(os.environ, STAR_KERNEL=value)
    res = subprocess.run(
        [sys.executable, "-c", "from star import _core; print(_core.kernel())"],
        capture_output=True,
        text=True,
        env=env,
    )
    if value == "scalar":
        assert res.returncode == 0 and res.stdout.strip() == "scalar"
    else:
        assert res.returncode != 0
        assert f"STAR_KERNEL={value} is not a kernel; the kernels are scalar" in res.stderr
        assert "this CPU runs scalar" in res.stderr


@pytest.mark.parametrize("dims", SHAPES, ids=lambda d: "x".join(map(str, d)))
def test_int16_bit_exact_with_the_numpy_reference(kernel, dims):
    rng = np.random.default_rng(sum(dims))
    qnet = Q.quantize(random_actor(rng, dims), rng.normal(0, 1.0, (2000, dims[0])))
    core = qnet.to_core()
    n = 4099  # not a multiple of any block (8, 16 rows) nor of the float path's 64
    x = rng.normal(0, 1.0, (n, dims[0])).astype(np.float32)
    x[: n // 10] *= 50.0  # saturating inputs
    xq = Q.quantize_input_reference(x, qnet.input_frac)
    assert np.array_equal(core.quantize_input(x), xq)
    ref = Q.forward_q_reference(qnet, xq)
    assert np.array_equal(core.forward_q(xq), ref)
    yf = core.forward(x)
    assert np.array_equal(yf, ref.astype(np.float32) * np.float32(2.0**-qnet.output_frac))
    for m in (1, 2, 3, 4, 5, 15, 17, 33):  # the small batches: one-sample and partial blocks
        assert np.array_equal(core.forward_q(xq[:m]), ref[:m])
    for i in range(0, 60, 7):
        assert np.array_equal(core.forward(x[i]), yf[i])
    assert np.array_equal(core.forward(x, threads=2), yf)


def test_int16_raw_extremes_and_extreme_weights(kernel):
    rng = np.random.default_rng(7)
    for dims in ([14, 48, 48, 7], [5, 260, 3]):
        qnet = Q.quantize(random_actor(rng, dims, scale=3.0), rng.normal(0, 1, (500, dims[0])))
        core = qnet.to_core()
        xq = rng.integers(-32768, 32768, (3001, dims[0])).astype(np.int16)
        xq[:4] = [[-32768], [32767], [0], [-1]]
        assert np.array_equal(core.forward_q(xq), Q.forward_q_reference(qnet, xq))
    layers = []
    dims = [9, 33, 17, 4]
    for i, o in zip(dims[:-1], dims[1:], strict=True):
        W = rng.choice([-32767, 32767, 0, 1, -1], size=(o, i)).astype(np.int16)
        b = rng.choice([-32768, 32767, 0], size=o).astype(np.int16)
        layers.append((W, b))
    # shifts 3, 5, 15; then formats whose shift is 0 and negative (the int64 and
    # float64 running sums)
    for wf, bf, fi, fo in (((15, 2, 30), (3, 17, 6), 0, 30), ((0, 15, 15), (0, 15, 15), 0, 0)):
        qnet = Q.QuantizedNetwork(
            layers=tuple(layers), weight_frac=wf, bias_frac=bf, input_frac=fi, output_frac=fo
        )
        core = qnet.to_core()
        xq = rng.integers(-32768, 32768, (2001, 9)).astype(np.int16)
        assert np.array_equal(core.forward_q(xq), Q.forward_q_reference(qnet, xq))


@pytest.mark.parametrize("dims", [[14, 48, 48, 48, 48, 7], [14, 413, 413, 7], [13, 5, 6], [1, 1]])
def test_fp32_matches_the_float64_reference(kernel, dims):
    rng = np.random.default_rng(len(dims) + dims[1])
    layers = random_actor(rng, dims, scale=1.0, bias=0.1)
    net = _core.Fp32Network(layers)
    x = rng.normal(0, 1, (1037, dims[0])).astype(np.float32)
    ref = Q.float_forward(layers, x)
    y = net.forward(x)
    tol = 1e-5 * max(1.0, np.sqrt(dims[1] / 48))  # float32 sums of longer rows
    assert np.abs(y - ref).max() < tol
    for m in (1, 3, 4, 31, 33):
        assert np.abs(net.forward(x[:m]) - ref[:m]).max() < tol
    assert np.abs(net.forward(x[5]) - ref[5]).max() < tol
    assert np.abs(net.forward(x, threads=2) - y).max() < 1e-6


def test_every_kernel_gives_the_same_int16_results():
    """Across kernels in one process: the same network, bit for bit."""
    rng = np.random.default_rng(11)
    qnet = Q.quantize(random_actor(rng, [14, 69, 69, 69, 69, 7]), rng.normal(0, 1, (500, 14)))
    core = qnet.to_core()
    x = rng.normal(0, 1, (777, 14)).astype(np.float32)
    before = _core.kernel()
    try:
        outs = {}
        for k in KERNELS:
            _core.set_kernel(k)
            outs[k] = core.forward(x)
    finally:
        _core.set_kernel(before)
    for k in KERNELS:
        assert np.array_equal(outs[k], outs["scalar"]), k


def test_star_info_cpu(capsys):
    from star.cli import main

    assert main(["info", "--cpu"]) == 0
    out = capsys.readouterr().out
    assert f"kernel       {_core.kernel()}" in out
    assert "supported    " + ", ".join(KERNELS) in out
    assert main(["info", "--cpu", "--json"]) == 0
    cpu = json.loads(capsys.readouterr().out)["cpu"]
    assert cpu["kernel"] == _core.kernel() and cpu["supported"] == KERNELS
    assert cpu["kernels"] == _core.kernels() and cpu["features"] == _core.cpu_features()
    with pytest.raises(SystemExit) as e:  # neither --robot nor --cpu: argparse's error
        main(["info"])
    assert e.value.code == 2
    assert "--robot (or --cpu)" in capsys.readouterr().err


@pytest.mark.skipif(
    shutil.which("aarch64-linux-gnu-g++") is None or shutil.which("qemu-aarch64") is None,
    reason="needs g++-aarch64-linux-gnu and qemu-user (apt-get install)",
)
def test_aarch64_neon_kernels_under_qemu():
    """cpp/run_aarch64_tests.sh: the NEON kernels cross-compiled, run under qemu-aarch64,
    bit-exact with the reference loops and with the x86-64 kernels' outputs."""
    script = Path(__file__).resolve().parents[1] / "cpp" / "run_aarch64_tests.sh"
    res = subprocess.run(
        ["bash", str(script)],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHON=sys.executable),
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "kernel = neon" in res.stdout and "results agree" in res.stdout
