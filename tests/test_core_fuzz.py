"""Every star._core entry point, driven with random types, shapes and values: errors are
Python exceptions, never a crash of the interpreter (issue 13).

The calls run in a child process, so a segfault fails this test instead of killing the
test run; the child stops after a fixed wall-clock budget.
"""

import subprocess
import sys
import textwrap

FUZZ = textwrap.dedent(
    r"""
    import sys, time
    import numpy as np
    from star import _core
    from star.hardware.accelerator import load_spec

    rng = np.random.default_rng(int(sys.argv[1]))
    budget = float(sys.argv[2])

    def value():
        k = int(rng.integers(0, 16))
        shape = tuple(int(s) for s in rng.integers(0, 20, size=int(rng.integers(0, 4))))
        return [
            None, "abc", b"\x00\x01", 3, -1, 2**70, float("nan"), float("inf"), [], [[1, 2]],
            {"a": 1}, np.array([object()] * 5, dtype=object),
            rng.normal(0, 1e6, shape).astype(np.float32),
            rng.integers(-40000, 40000, shape).astype(np.int64),
            rng.integers(-32768, 32767, shape).astype(np.int16),
            np.zeros(shape, dtype=np.complex64),
        ][k]

    rng0 = np.random.default_rng(0)
    layers = [(rng0.normal(size=(5, 14)).astype(np.float32), np.zeros(5, np.float32)),
              (rng0.normal(size=(7, 5)).astype(np.float32), np.zeros(7, np.float32))]
    fp = _core.Fp32Network(layers)
    qi = [(np.ones((5, 14), np.int16), np.ones(5, np.int16)),
          (np.ones((7, 5), np.int16), np.ones(7, np.int16))]
    iq = _core.Int16Network(qi, [12, 12], [12, 12], 10, 10)
    spec = load_spec("star-paper")
    acc = _core.Accelerator(spec)
    fields = spec.to_dict()

    def spec_fields():
        d = dict(fields)
        key = list(d)[int(rng.integers(0, len(d)))]
        d[key] = value() if rng.random() < 0.5 else float(rng.choice([0, -1, 1e300, 2**63, 1e-300]))
        return d

    calls = [
        lambda: _core.partition_of(value(), value()),
        lambda: _core.partition_of(rng.normal(size=(4, 3)), value()),
        lambda: _core.tanh_q15(value()),
        lambda: _core.requantize(value(), value()),
        lambda: _core.quantize_input(value(), value()),
        lambda: _core.Fp32Network(value()),
        lambda: _core.Fp32Network([(value(), value())]),
        lambda: _core.Int16Network([(value(), value())], [value()], [value()], value(), value()),
        lambda: _core.Int16Network(qi, [12, 12], [12, 12], value(), value()),
        lambda: fp.forward(value()),
        lambda: iq.forward(value()),
        lambda: iq.forward_q(value()),
        lambda: iq.forward_q_reference(value()),
        lambda: iq.quantize_input(value()),
        lambda: _core.HardwareSpec(value()),
        lambda: _core.Accelerator(_core.HardwareSpec(spec_fields())).infer(
            fp, rng.normal(size=(2, 14))),
        lambda: _core.Accelerator(_core.HardwareSpec(spec_fields())).account(iq, 3),
        lambda: acc.infer(fp, value()),
        lambda: acc.infer(iq, value()),
        lambda: acc.account(fp, value()),
        lambda: acc.load_cost(value()),
        lambda: acc.load(value()),
        lambda: acc.fits(value()),
        lambda: acc.is_resident(value()),
        lambda: acc.inference_cost(value()),
        lambda: acc.account(iq, value()),
        lambda: acc.infer(value(), value()),
        lambda: acc.evict(),
        lambda: acc.reset_counters() if rng.random() < 0.05 else None,
        lambda: acc.counters + value(),
        lambda: spec[value()],
        lambda: getattr(spec, str(value())),
        lambda: _core.mac_rate_probe(float(rng.choice([-1.0, 0.0, float("nan"), 1e300, 1e-4]))),
        lambda: _core.tanh_coefficients(),
        lambda: _core.simd_kernel(),
        lambda: _core.set_kernel(value()),
        # every kernel this CPU runs takes its turn with the calls around it
        lambda: _core.set_kernel(str(rng.choice(_core.kernels_supported()))),
        lambda: _core.kernels_supported(),
        lambda: fp.layers(),
        lambda: iq.formats(),
    ]
    n = errors = 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < budget:
        f = calls[int(rng.integers(0, len(calls)))]
        n += 1
        try:
            f()
        except (ValueError, TypeError, OverflowError, RuntimeError, KeyError, IndexError,
                AttributeError, MemoryError):
            errors += 1
    print(n, errors)
    """
)


def test_core_entry_points_survive_random_input(tmp_path):
    script = tmp_path / "fuzz.py"
    script.write_text(FUZZ)
    for seed in (0, 1):
        # the interpreter's own flags (-S under cpp/run_sanitized_python.sh) carry over
        flags = subprocess._args_from_interpreter_flags()
        res = subprocess.run(
            [sys.executable, *flags, str(script), str(seed), "4"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert res.returncode == 0, f"seed {seed}: rc {res.returncode}\n{res.stderr[-2000:]}"
        n, errors = map(int, res.stdout.split())
        assert n > 100 and 0 < errors < n
