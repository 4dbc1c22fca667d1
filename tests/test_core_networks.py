"""star._core networks from Python: shapes, sizes, fp32 numerics, errors."""

import numpy as np
import pytest

from star import _core
from star.hardware.quantize import float_forward, quantize


@pytest.fixture(params=_core.kernels_supported())
def kernel(request):
    """Each kernel this CPU runs (tests/test_kernels.py covers them in depth)."""
    before = _core.kernel()
    _core.set_kernel(request.param)
    yield request.param
    _core.set_kernel(before)


def actor(rng, dims):
    return [
        (
            rng.normal(0, 1 / np.sqrt(i), (o, i)).astype(np.float32),
            rng.normal(0, 0.1, o).astype(np.float32),
        )
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]


DIMS = [[14, 48, 48, 48, 48, 7], [13, 5, 6], [1, 1], [3, 200, 2]]


@pytest.mark.parametrize("dims", DIMS)
def test_fp32_network_matches_numpy(dims, kernel):
    rng = np.random.default_rng(len(dims))
    layers = actor(rng, dims)
    net = _core.Fp32Network(layers, "t")
    assert net.layer_sizes == dims and net.precision == "fp32" and net.tag == "t"
    params = sum(i * o + o for i, o in zip(dims[:-1], dims[1:], strict=True))
    assert net.num_params == params and net.param_bytes == net.nbytes == 4 * params
    assert net.macs == sum(i * o for i, o in zip(dims[:-1], dims[1:], strict=True))
    assert net.activations == sum(dims[1:-1])
    x = rng.normal(0, 1, (1000, dims[0])).astype(np.float32)
    y = net.forward(x)
    assert y.dtype == np.float32 and y.shape == (1000, dims[-1])
    assert np.abs(y - float_forward(layers, x)).max() < 1e-5
    assert np.allclose(net.forward(x[3]), y[3], atol=1e-6)
    back = net.layers()
    assert all(
        np.array_equal(a, c) and np.array_equal(b, d)
        for (a, b), (c, d) in zip(back, layers, strict=True)
    )


@pytest.mark.parametrize("dims", DIMS)
def test_fp32_network_matches_torch(dims, kernel):
    """The extension against torch's float32 Linear + Tanh, the layers training builds.

    cpp/run_sanitized_python.sh leaves this one out (-k "not matches_torch"): under its
    LD_PRELOADed AddressSanitizer, torch once gave its first rows 6e-5 off the float64
    reference while the extension's stayed within 1e-7 of it (CI, 2026-12-18), and
    torch's numerics are not what that run checks."""
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(len(dims))
    layers = actor(rng, dims)
    x = rng.normal(0, 1, (1000, dims[0])).astype(np.float32)
    y = _core.Fp32Network(layers, "t").forward(x)
    mods = []
    for li, (W, b) in enumerate(layers):
        lin = torch.nn.Linear(W.shape[1], W.shape[0])
        with torch.no_grad():
            lin.weight.copy_(torch.from_numpy(W))
            lin.bias.copy_(torch.from_numpy(b))
        mods.append(lin)
        if li < len(layers) - 1:
            mods.append(torch.nn.Tanh())
    with torch.no_grad():
        ref = torch.nn.Sequential(*mods)(torch.from_numpy(x)).numpy()
    assert np.abs(y - ref).max() < 1e-5


def test_int16_network_properties():
    rng = np.random.default_rng(0)
    q = quantize(actor(rng, [14, 48, 48, 48, 48, 7]), rng.normal(0, 1, (100, 14)))
    net = q.to_core("p0")
    assert net.precision == "int16" and net.param_bytes == 2 * net.num_params == q.param_bytes
    assert net.weight_frac == list(q.weight_frac) and net.bias_frac == list(q.bias_frac)
    assert net.input_frac == q.input_frac and net.output_frac == q.output_frac
    fm = net.formats()
    assert [f["shift"] for f in fm] == [f.shift for f in q.formats()]
    assert fm[1]["in_frac"] == 15 and fm[0]["out_frac"] == 12
    for (W, b), (W2, b2) in zip(net.layers(), q.layers, strict=True):
        assert np.array_equal(W, W2) and np.array_equal(b, b2) and W.dtype == np.int16
    assert net.id != q.to_core().id  # each construction is a new identity
    assert "Int16Network" in repr(net)


def test_input_errors_are_valueerrors():
    rng = np.random.default_rng(1)
    layers = actor(rng, [5, 6, 2])
    for net in (_core.Fp32Network(layers), quantize(layers, np.ones((3, 5))).to_core()):
        with pytest.raises(ValueError, match=r"shape \(5,\) or \(N, 5\), got \(4,\)"):
            net.forward(np.zeros(4))
        with pytest.raises(ValueError, match=r"got \(2, 3, 5\)"):
            net.forward(np.zeros((2, 3, 5)))
        x = np.zeros((4, 5), np.float32)
        x[2, 1] = np.nan
        with pytest.raises(ValueError, match="row 2 is not finite"):
            net.forward(x)
        x[2, 1] = -np.inf
        with pytest.raises(ValueError, match="row 2 is not finite"):
            net.forward(x)
        assert net.forward(np.zeros((0, 5))).shape == (0, 2)
        # float64 and lists are converted
        assert np.array_equal(net.forward([0.1] * 5), net.forward(np.full(5, 0.1, np.float32)))


def test_bad_layers_are_rejected():
    with pytest.raises(ValueError, match="does not match the previous layer"):
        _core.Fp32Network([(np.zeros((3, 4)), np.zeros(3)), (np.zeros((2, 4)), np.zeros(2))])
    with pytest.raises(ValueError, match="b must have shape"):
        _core.Fp32Network([(np.zeros((3, 4)), np.zeros(2))])
    with pytest.raises(ValueError, match="not finite"):
        _core.Fp32Network([(np.full((3, 4), np.nan), np.zeros(3))])
    W = np.zeros((3, 4), np.int16)
    W[0, 0] = -32768
    with pytest.raises(ValueError, match="-32768"):
        _core.Int16Network([(W, np.zeros(3, np.int16))], [10], [10], 10, 10)
    with pytest.raises(ValueError, match="integer dtype"):
        _core.Int16Network([(np.zeros((3, 4)), np.zeros(3, np.int16))], [10], [10], 10, 10)
    with pytest.raises(ValueError, match="outside int16"):
        _core.Int16Network([(np.full((3, 4), 40000), np.zeros(3, np.int16))], [10], [10], 10, 10)
    with pytest.raises(ValueError, match="input_frac"):
        _core.Int16Network(
            [(np.zeros((3, 4), np.int16), np.zeros(3, np.int16))], [10], [10], 31, 10
        )
    with pytest.raises(ValueError, match="one entry per layer"):
        _core.Int16Network(
            [(np.zeros((3, 4), np.int16), np.zeros(3, np.int16))], [10, 1], [10], 3, 10
        )
    with pytest.raises(ValueError, match="int16 input"):
        _core.Int16Network(
            [(np.zeros((3, 4), np.int16), np.zeros(3, np.int16))], [10], [10], 3, 10
        ).forward_q(np.zeros(4))


def test_mac_rate_probe_is_positive():
    assert _core.mac_rate_probe(0.01) > 1e8
    assert _core.simd_kernel() in _core.kernels_supported()


def test_forward_over_threads_matches_one_thread(kernel):
    """forward(x, threads=) splits rows over threads: int16 bit for bit, fp32 to rounding;
    errors name the first bad row whichever thread meets it."""
    rng = np.random.default_rng(3)
    layers = actor(rng, [14, 48, 48, 7])
    x = rng.normal(0, 1, (2003, 14)).astype(np.float32)
    f = _core.Fp32Network(layers)
    q = quantize(layers, x).to_core()
    for threads in (0, 2, 3, 64):
        assert np.array_equal(q.forward(x, threads=threads), q.forward(x))
        assert np.abs(f.forward(x, threads=threads) - f.forward(x)).max() < 1e-6
    with pytest.raises(ValueError, match="threads must be >= 0"):
        f.forward(x, threads=-1)
    bad = x.copy()
    bad[1999, 2] = np.inf
    bad[700, 0] = np.nan  # another range than row 1999
    for net in (f, q):
        with pytest.raises(ValueError, match="input row 700 is not finite"):
            net.forward(bad, threads=3)
