"""Quantiser and fixed-point arithmetic: the NumPy reference, the C++ core and their agreement.

The core claim: star._core.Int16Network computes exactly what
star.hardware.quantize.forward_q_reference computes (pure NumPy int64), for networks
of several shapes on 10^5 random inputs, saturating inputs included.
"""

import numpy as np
import pytest

from star import _core
from star.hardware import quantize as Q


def random_actor(rng, dims, scale=1.0, bias=0.2):
    return [
        (
            (rng.normal(0.0, scale / np.sqrt(i), (o, i))).astype(np.float32),
            rng.normal(0.0, bias, o).astype(np.float32),
        )
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]


# ---------------------------------------------------------------- constants and primitives


def test_constants_match_the_core():
    assert Q.TANH_IN_FRAC == _core.TANH_IN_FRAC == 12
    assert Q.HIDDEN_FRAC == _core.HIDDEN_FRAC == 15
    assert (Q.MIN_FRAC, Q.MAX_FRAC) == (_core.MIN_FRAC, _core.MAX_FRAC)
    assert Q.MAX_BIAS_SHIFT == _core.MAX_BIAS_SHIFT


def test_tanh_coefficients_are_the_cores():
    c = Q.TANH_COEFFICIENTS
    assert c.dtype == np.int16 and c.shape == (5, 16)
    assert np.array_equal(c, _core.tanh_coefficients())
    assert np.all(np.diff(c[0].astype(int)) >= 0) and c[0, -1] == 32767


def test_tanh_unit_error():
    """Max error of the hardware tanh over every Q3.12 input, against float64 tanh."""
    err, worst = Q.tanh_max_error()
    assert err == pytest.approx(_core.TANH_MAX_ABS_ERROR, rel=1e-3)
    assert err < 1.1 / 32768  # 3.284e-05 = 1.076 LSB of Q0.15 (docs/fixed_point.md)
    z = np.arange(-32768, 32768).astype(np.int16)
    y = Q.tanh_q15_reference(z)
    assert np.array_equal(y, _core.tanh_q15(z))
    # exactly odd, monotone, saturates at +-32767
    assert np.array_equal(y[1:], -y[1:][::-1])
    assert np.all(np.diff(y.astype(int)) >= 0)
    assert y[0] == -32767 and y[-1] == 32767 and y[32768] == 0


def test_rounding_rule_half_up_and_saturation():
    acc = np.array([5, -5, 3, -3, 7, -7, -1, 1, 40000 << 4, -(40000 << 4)], dtype=np.int64)
    # x.5 goes up: 2.5 -> 3, -2.5 -> -2, 1.5 -> 2, -1.5 -> -1, 3.5 -> 4, -3.5 -> -3, ...
    assert Q.requantize_reference(acc[:8], 1).tolist() == [3, -2, 2, -1, 4, -3, 0, 1]
    assert Q.requantize_reference(np.array([7, -7, 5, -5, -6]), 2).tolist() == [2, -2, 1, -1, -1]
    assert Q.requantize_reference(acc[8:], 4).tolist() == [32767, -32768]
    assert Q.requantize_reference(np.array([3, -3, 9000, -9000]), -2).tolist() == [
        12,
        -12,
        32767,
        -32768,
    ]
    # the core's requantize is the same function
    rng = np.random.default_rng(0)
    a = rng.integers(-(2**50), 2**50, 20000)
    for s in (-12, -1, 0, 1, 2, 13, 27, 40):
        assert np.array_equal(Q.requantize_reference(a, s), _core.requantize(a, s)), s


def test_input_quantisation_matches_the_core():
    rng = np.random.default_rng(1)
    x = np.concatenate(
        [
            rng.normal(0, 3, 50000),
            (rng.integers(-40000, 40000, 20000) + 0.5) / 4096,  # exact ties
            [0.5 / 4096, -0.5 / 4096, 8.0, -8.0, 1e30, -1e30, 0.0, -0.0, 7.99988, 1e-40, 3e38],
        ]
    ).astype(np.float32)
    for f in (0, 5, 12, 15, 30):
        assert np.array_equal(Q.quantize_input_reference(x, f), _core.quantize_input(x, f)), f
    q = Q.quantize_input_reference(np.array([0.5, -0.5, 1.5, -1.5], np.float32), 0)
    assert q.tolist() == [1, 0, 2, -1]  # ties towards +inf
    with pytest.raises(ValueError, match="not finite"):
        Q.quantize_input_reference(np.array([1.0, np.nan]), 12)
    with pytest.raises(ValueError, match="not finite"):
        _core.quantize_input(np.array([np.inf], np.float32), 12)


def test_frac_for_max():
    assert Q.frac_for_max(1.0) == 14  # 1.0 * 2^15 = 32768 does not fit
    assert Q.frac_for_max(0.99998) == 15
    assert Q.frac_for_max(2.0) == 13
    assert Q.frac_for_max(7.9) == 12
    assert Q.frac_for_max(0.0) == 15
    assert Q.frac_for_max(1e-12) == 30
    assert Q.frac_for_max(1e6) == 0
    with pytest.raises(ValueError):
        Q.frac_for_max(float("nan"))


# ---------------------------------------------------------------- bit-exactness


SHAPES = [
    [14, 48, 48, 48, 48, 7],  # Panda actor, 16 KB int16
    [13, 21, 21, 21, 21, 6],  # DRV90L actor, ~4 KB
    [3, 5, 2],
    [1, 1],
    [16, 9, 17, 1],
    [20, 300, 7],  # > 254 inputs per row in the next layer: several int32 chunks
    [33, 40, 17],  # odd input, 16 pairs (2 tiles of the block fill); 17 outputs (8 + 8 + 1)
    [18, 12, 10],  # 9 pairs (8 + 1); 10 outputs (8 + 2)
]


@pytest.mark.parametrize("dims", SHAPES, ids=lambda d: "x".join(map(str, d)))
def test_core_is_bit_exact_with_the_numpy_reference(dims):
    rng = np.random.default_rng(sum(dims))
    actor = random_actor(rng, dims, scale=2.0)
    calib = rng.normal(0, 1.0, (2000, dims[0]))
    qnet = Q.quantize(actor, calib)
    core = qnet.to_core()
    n = 100_003  # not a multiple of the kernels' blocks (8 rows, 64 rows)
    # Mostly in-range inputs, 10% far outside the calibrated range (they saturate).
    x = rng.normal(0, 1.0, (n, dims[0])).astype(np.float32)
    x[: n // 10] *= 50.0
    xq_ref = Q.quantize_input_reference(x, qnet.input_frac)
    assert np.array_equal(core.quantize_input(x), xq_ref)
    assert np.mean((xq_ref == 32767) | (xq_ref == -32768)) > 0.01  # saturation is exercised
    y_ref = Q.forward_q_reference(qnet, xq_ref)
    assert np.array_equal(core.forward_q(xq_ref), y_ref)
    # float in / out path, batched and one sample at a time
    yf = core.forward(x)
    assert np.array_equal(yf, y_ref.astype(np.float32) * np.float32(2.0**-qnet.output_frac))
    for i in range(0, 200, 7):
        assert np.array_equal(core.forward(x[i]), yf[i])
        assert np.array_equal(core.forward_q(xq_ref[i]), y_ref[i])


def test_bit_exact_on_raw_int16_extremes():
    """Every int16 input is valid: random full-range codes and the corners."""
    rng = np.random.default_rng(7)
    for dims in ([14, 48, 48, 7], [5, 260, 3]):
        qnet = Q.quantize(random_actor(rng, dims, scale=3.0), rng.normal(0, 1, (500, dims[0])))
        core = qnet.to_core()
        xq = rng.integers(-32768, 32768, (20000, dims[0])).astype(np.int16)
        xq[:4] = [[-32768], [32767], [0], [-1]]
        ref = Q.forward_q_reference(qnet, xq)
        assert np.array_equal(core.forward_q(xq), ref)
        assert np.array_equal(core.forward_q_reference(xq), ref)


def test_bit_exact_with_extreme_weights():
    """Weights at +-32767 and biases at the int16 corners, hand-made formats."""
    rng = np.random.default_rng(3)
    layers = []
    dims = [9, 33, 17, 4]
    for i, o in zip(dims[:-1], dims[1:], strict=True):
        W = rng.choice([-32767, 32767, 0, 1, -1], size=(o, i)).astype(np.int16)
        b = rng.choice([-32768, 32767, 0], size=o).astype(np.int16)
        layers.append((W, b))
    qnet = Q.QuantizedNetwork(
        layers=tuple(layers),
        weight_frac=(15, 2, 30),
        bias_frac=(3, 17, 6),
        input_frac=0,
        output_frac=30,
    )
    assert [f.shift for f in qnet.formats()] == [3, 5, 15]
    core = qnet.to_core()
    xq = rng.integers(-32768, 32768, (5000, 9)).astype(np.int16)
    assert np.array_equal(core.forward_q(xq), Q.forward_q_reference(qnet, xq))


# ---------------------------------------------------------------- quantiser


def test_quantiser_formats_and_error():
    rng = np.random.default_rng(11)
    actor = random_actor(rng, [14, 48, 48, 48, 48, 7])
    x = rng.uniform(-2.5, 2.5, (5000, 14))
    qnet = Q.quantize(actor, x)
    assert qnet.input_frac == 13  # max |x| < 4 -> Q2.13
    for (W, b), wf, (Wf, _bf) in zip(qnet.layers, qnet.weight_frac, actor, strict=True):
        assert W.dtype == np.int16 and b.dtype == np.int16
        assert W.min() >= -32767
        assert np.abs(Wf).max() * 2.0**wf <= 32767.5 and np.abs(Wf).max() * 2.0 ** (wf + 1) > 32767
        assert np.abs(W.astype(float) * 2.0**-wf - Wf).max() <= 2.0 ** -(wf + 1) + 1e-12
    err = Q.quantization_error(actor, x, qnet)
    assert err["samples"] == 5000
    # 16-bit arithmetic keeps the output error at a few output LSBs (here ~1e-4 rad)
    assert err["max_abs"] < 2e-3
    assert err["max_abs"] < 64 * err["output_lsb"]
    assert err["output_saturated_fraction"] == 0.0
    assert 0 < err["rms"] <= err["max_abs"]


def test_quantiser_takes_torch_sequential():
    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    seq = torch.nn.Sequential(
        torch.nn.Linear(13, 21),
        torch.nn.Tanh(),
        torch.nn.Linear(21, 21),
        torch.nn.Tanh(),
        torch.nn.Linear(21, 6),
    )
    rng = np.random.default_rng(2)
    x = rng.normal(0, 1, (3000, 13)).astype(np.float32)
    qnet = Q.quantize(seq, x)
    assert qnet.layer_sizes == [13, 21, 21, 6]
    with torch.no_grad():
        ref = seq(torch.from_numpy(x)).numpy()
    assert np.abs(qnet.to_core().forward(x) - ref).max() < 2e-3
    # same weights as a (W, b) list give the same network
    layers = Q.as_float_layers(seq)
    q2 = Q.quantize(layers, x)
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(qnet.layers, q2.layers, strict=True))
    bad = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
    with pytest.raises(ValueError, match="Tanh"):
        Q.quantize(bad, np.zeros((1, 3)))


def test_quantiser_input_errors():
    rng = np.random.default_rng(0)
    actor = random_actor(rng, [4, 8, 2])
    with pytest.raises(ValueError, match="shape"):
        Q.quantize(actor, np.zeros((10, 5)))
    with pytest.raises(ValueError, match="NaN"):
        Q.quantize(actor, np.full((3, 4), np.nan))
    with pytest.raises(ValueError, match="does not match"):
        Q.quantize(
            [(np.zeros((3, 4)), np.zeros(3)), (np.zeros((2, 5)), np.zeros(2))], np.zeros((1, 4))
        )
    with pytest.raises(ValueError, match="int16 network"):
        Q.as_float_layers(Q.quantize(actor, np.ones((2, 4))).to_core())


def test_large_bias_is_kept_within_the_bias_shift_limit():
    # A layer whose natural bias format would need a shift above MAX_BIAS_SHIFT.
    W = np.full((2, 3), 1e-9, np.float32)
    b = np.array([3.0, -2.0], np.float32)
    qnet = Q.quantize([(W, b)], np.full((4, 3), 1e-5, np.float32))
    f = qnet.formats()[0]
    assert 0 <= f.bias_shift <= Q.MAX_BIAS_SHIFT
    assert qnet.meta["notes"]  # says so
    qnet.to_core()  # the core accepts it
