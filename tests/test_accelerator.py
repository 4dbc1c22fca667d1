"""Hardware spec files and the accelerator emulator (star.hardware.accelerator over star._core)."""

import json
import math
import threading

import numpy as np
import pytest

from star import _core
from star.hardware.accelerator import (
    SpecError,
    list_specs,
    load_spec,
    make_accelerator,
    read_spec_file,
    report_summary,
    spec_from_fields,
    specs_dir,
    with_fields,
)
from star.hardware.quantize import quantize


def actor(rng, dims):
    return [
        (rng.normal(0, 1 / np.sqrt(i), (o, i)).astype(np.float32), np.zeros(o, np.float32))
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]


def int16_net(rng, dims):
    return quantize(actor(rng, dims), rng.normal(0, 1, (200, dims[0]))).to_core()


# ---------------------------------------------------------------- spec files


def test_shipped_specs_have_a_source_for_every_field():
    names = list_specs()
    assert {"star-paper", "star-16kb-macro"} <= set(names)
    fields = set(_core.HardwareSpec.field_names())
    for name in names:
        sf = read_spec_file(name)
        assert set(sf.fields()) == fields
        assert set(sf.sources) == fields
        assert all(len(s) > 20 for s in sf.sources.values()), name


def test_paper_reading_and_literal_macro():
    paper = load_spec("star-paper")
    macro = load_spec("star-16kb-macro")
    assert paper.sram_bytes >= 32 * 1024  # the paper's 32 KB Panda actor fits
    assert macro.sram_bytes == 2048  # 16 Kb literally
    for s in (paper, macro):
        assert s.spi_ns_per_transfer == 25.0  # paper IV-A
        assert s.activation_latency_ns == 2.0  # paper IV-A
    assert paper.supports_fp32 and paper.supports_int16
    assert macro.supports_int16 and not macro.supports_fp32
    assert load_spec(specs_dir() / "star-paper.json").to_dict() == paper.to_dict()


def write_spec(tmp_path, mutate):
    doc = json.loads((specs_dir() / "star-paper.json").read_text())
    mutate(doc)
    p = tmp_path / "spec.json"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["spec"].update(sram_bytes=0), "'sram_bytes'"),
        (
            lambda d: d["spec"].update(mac_latency_ns_int16=-1.0),
            "'mac_latency_ns_int16' must be >= 0",
        ),
        (lambda d: d["spec"].update(spi_ns_per_transfer=0), "'spi_ns_per_transfer' must be > 0"),
        (lambda d: d["spec"].update(sram_kb=32), "unknown field 'sram_kb'"),
        (lambda d: d["spec"].pop("spi_lanes"), "'spi_lanes' is missing"),
        (lambda d: d["spec"].update(spi_lanes=1.5), "'spi_lanes' must be a whole number"),
        (lambda d: d["spec"].update(supports_fp32=1), "'supports_fp32' must be true or false"),
        (lambda d: d["spec"].update(static_power_mw="0"), "'static_power_mw' must be a number"),
        (lambda d: d["spec"].update(parallel_macs=True), "'parallel_macs' must be a number"),
        (lambda d: d["spec"].update(sram_bytes=10**400), "'sram_bytes' is too large"),
        (lambda d: d["spec"].update(spi_ns_per_transfer=10**400), "is too large for a number"),
        # each field is fine, their product (what the cost model divides by) wraps to 0
        (
            lambda d: d["spec"].update(spi_bits_per_transfer=2**32, spi_lanes=2**32),
            "x spi_lanes must be at most 2^53",
        ),
        (lambda d: d["sources"].pop("sram_bytes"), "'sram_bytes' has no source"),
        (lambda d: d["sources"].update(foo="x"), "unknown field(s) ['foo']"),
        (lambda d: d.pop("sources"), "missing top-level key"),
        (lambda d: d.update(extra=1), "unknown top-level key"),
        (lambda d: d.update(version=2), "version"),
    ],
)
def test_bad_spec_files_name_the_field(tmp_path, mutate, message):
    path = write_spec(tmp_path, mutate)
    with pytest.raises(SpecError) as exc:
        load_spec(path)
    assert message in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_unknown_spec_name_lists_the_shipped_ones():
    with pytest.raises(ValueError, match="star-paper"):
        load_spec("no-such-chip")


def test_spec_from_fields_round_trips():
    paper = load_spec("star-paper")
    s = spec_from_fields(paper.to_dict(), "copy")
    assert s.to_dict() == paper.to_dict() and s.name == "copy"
    with pytest.raises(ValueError, match="'sram_bytes' must be a whole number >= 1"):
        spec_from_fields({**paper.to_dict(), "sram_bytes": 0})
    with pytest.raises(AttributeError):
        _ = paper.no_such_field


def test_spec_item_and_attribute_access_agree_with_to_dict():
    # Item access once returned a value from a freed temporary dict (a crash on floats).
    paper = load_spec("star-paper")
    d = paper.to_dict()
    for _ in range(3):
        for k, v in d.items():
            assert paper[k] == v and getattr(paper, k) == v
    with pytest.raises(KeyError, match="no field 'nope'"):
        _ = paper["nope"]


def test_with_fields_and_make_accelerator_overrides():
    paper = load_spec("star-paper")
    s = with_fields("star-paper", sram_bytes=1 << 20, spi_lanes=4)
    assert s.name == "star-paper" and s.sram_bytes == 1 << 20 and s.spi_lanes == 4
    assert {k: v for k, v in s.to_dict().items() if k not in ("sram_bytes", "spi_lanes")} == {
        k: v for k, v in paper.to_dict().items() if k not in ("sram_bytes", "spi_lanes")
    }
    assert paper.sram_bytes == 32768  # the original is untouched
    acc = make_accelerator(paper, spi_ns_per_transfer=5.0, name="fast")
    assert acc.spec.name == "fast" and acc.spec.spi_ns_per_transfer == 5.0
    assert acc.load_cost(8).load_ns == pytest.approx(64 * 5.0)  # 64 bits, 1 bit per transfer
    with pytest.raises(ValueError, match="sram_bytes"):
        with_fields(paper, sram_bytes=0)


# ---------------------------------------------------------------- emulator


def test_residency_and_costs_follow_the_spec_formulas():
    rng = np.random.default_rng(0)
    spec = load_spec("star-paper")
    acc = make_accelerator(spec)
    net = int16_net(rng, [14, 48, 48, 48, 48, 7])
    other = int16_net(rng, [14, 48, 48, 48, 48, 7])
    assert (
        net.param_bytes
        == 2 * net.num_params
        == 2 * (14 * 48 + 48 + 3 * (48 * 48 + 48) + 48 * 7 + 7)
    )
    assert acc.fits(net) and not acc.is_resident(net)
    x = rng.normal(0, 1, (5, 14)).astype(np.float32)
    y, r = acc.infer(net, x)
    assert y.shape == (5, 7) and np.array_equal(y, net.forward(x))
    # load: ceil(8 B / (bits * lanes)) transfers of 25 ns, once
    transfers = math.ceil(8 * net.param_bytes / (spec.spi_bits_per_transfer * spec.spi_lanes))
    assert r.loads == 1 and r.bytes_loaded == net.param_bytes
    assert r.load_ns == pytest.approx(transfers * 25.0)
    assert r.load_pj == pytest.approx(
        net.param_bytes * 6600.0 + math.ceil(8 * net.param_bytes / 64) * 20.0
    )
    # 5 inferences: MACs x 1 ns, 4 x 48 tanh x 2 ns
    assert r.inferences == 5 and r.macs == 5 * net.macs
    assert r.compute_ns == pytest.approx(5 * net.macs * 1.0)
    assert r.activations == 5 * 4 * 48 and r.activation_ns == pytest.approx(5 * 4 * 48 * 2.0)
    assert r.sram_reads == 5 * math.ceil(8 * net.param_bytes / 64)
    assert r.compute_pj == pytest.approx(5 * net.macs * 1.1 + r.sram_reads * 20.0)
    assert r.total_ns == pytest.approx(r.load_ns + r.compute_ns + r.activation_ns)
    assert acc.is_resident(net) and acc.resident_id == net.id
    # resident: no more loading
    _, r2 = acc.infer(net, x[0])
    assert r2.loads == 0 and r2.load_ns == 0 and r2.load_pj == 0 and r2.inferences == 1
    assert acc.load(net).loads == 0
    # another network evicts it
    assert acc.load(other).loads == 1
    assert not acc.is_resident(net)
    _, r3 = acc.infer(net, x[0])
    assert r3.loads == 1
    # counters: the sum of every report, resettable
    c = acc.counters
    assert c.inferences == 5 + 1 + 1 and c.loads == 3
    assert c.total_pj == pytest.approx(
        r.total_pj + r2.total_pj + r3.total_pj + acc.load_cost(other.param_bytes).total_pj
    )
    summary = report_summary(acc)
    assert summary["spec"] == "star-paper" and summary["inferences"] == 7
    acc.reset_counters()
    assert acc.counters.inferences == 0 and acc.counters.total_ns == 0
    assert acc.is_resident(net)
    acc.evict()
    assert acc.resident_id == 0


def test_network_larger_than_sram_streams_in_tiles_every_inference():
    rng = np.random.default_rng(1)
    acc = make_accelerator("star-16kb-macro")
    small = int16_net(rng, [14, 20, 7])  # 2 * (14*20+20 + 20*7+7) = 894 B
    big = int16_net(rng, [14, 48, 48, 48, 48, 7])  # 16238 B > 2048
    assert acc.fits(small) and not acc.fits(big)
    acc.infer(small, np.zeros(14, np.float32))
    assert acc.load(big).loads == 0  # cannot be made resident
    assert acc.is_resident(small)
    _, r = acc.infer(big, np.zeros((3, 14), np.float32))
    tiles = math.ceil(big.param_bytes / 2048)
    assert r.loads == 3 * tiles and r.bytes_loaded == 3 * big.param_bytes
    assert r.load_ns == pytest.approx(3 * acc.load_cost(big.param_bytes).load_ns)
    assert acc.resident_id == 0  # streaming left nothing resident
    _, r = acc.infer(small, np.zeros(14, np.float32))
    assert r.loads == 1  # reloaded


def test_precision_mismatch_wrong_width_and_nan_raise_valueerror():
    rng = np.random.default_rng(2)
    macro = make_accelerator("star-16kb-macro")
    fp = _core.Fp32Network(actor(rng, [14, 8, 7]))
    with pytest.raises(ValueError, match="does not run fp32"):
        macro.infer(fp, np.zeros(14, np.float32))
    with pytest.raises(ValueError, match="does not run fp32"):
        macro.load(fp)
    assert macro.counters.inferences == 0
    acc = make_accelerator("star-paper")
    net = int16_net(rng, [14, 8, 7])
    with pytest.raises(ValueError, match=r"shape \(14,\) or \(N, 14\)"):
        acc.infer(net, np.zeros(13, np.float32))
    with pytest.raises(ValueError, match="row 1 is not finite"):
        acc.infer(net, np.array([[0] * 14, [0] * 13 + [np.nan]], np.float32))
    assert acc.counters.inferences == 0  # failed calls cost nothing


def test_account_and_pure_costs():
    rng = np.random.default_rng(3)
    acc = make_accelerator("star-paper")
    net = int16_net(rng, [14, 32, 32, 32, 32, 7])
    per = acc.inference_cost(net)
    r = acc.account(net, 100)
    assert r.inferences == 100 and r.macs == 100 * per.macs
    assert r.compute_ns == pytest.approx(100 * per.compute_ns)
    assert r.load_ns == pytest.approx(acc.load_cost(net.param_bytes).load_ns)
    assert (r + r).inferences == 200


def test_batched_inference_releases_the_gil():
    """Two threads share one network; results equal the single-thread ones."""
    rng = np.random.default_rng(4)
    net = int16_net(rng, [14, 64, 64, 7])
    xs = [rng.normal(0, 1, (20000, 14)).astype(np.float32) for _ in range(2)]
    want = [net.forward(x) for x in xs]
    got = [None, None]

    def run(i):
        got[i] = net.forward(xs[i])

    ts = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))


def test_huge_counts_are_errors_not_wrapped_counters_or_endless_loops():
    """Issue 13: counts past 2^64 wrapped to small numbers, and a 1-byte SRAM made a
    load loop once per byte."""
    import time

    rng = np.random.default_rng(0)
    fp = _core.Fp32Network(actor(rng, [14, 8, 7]))
    acc = make_accelerator(load_spec("star-paper"))
    with pytest.raises(ValueError, match="overflow 64 bits"):
        acc.account(fp, 2**62)
    assert acc.counters.inferences == 0  # nothing half-counted
    acc.account(fp, 2**40)
    with pytest.raises(ValueError, match="overflow 64 bits"):
        acc.account(fp, 2**60)  # fits alone, not on top of what is counted
    assert acc.counters.inferences == 2**40
    tiny = make_accelerator(with_fields("star-paper", sram_bytes=1))
    t0 = time.monotonic()
    r = tiny.load_cost(2**59)
    assert time.monotonic() - t0 < 0.1
    assert r.loads == 2**59 and r.sram_writes == 2**59  # 8 bits per 64-bit access -> 1 each
    with pytest.raises(ValueError, match="beyond the 2\\^60 bytes"):
        tiny.load_cost(2**63)
