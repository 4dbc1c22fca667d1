"""Single-network .npz files: round trips, no pickle, and clear errors for bad files."""

import io
import json
import zipfile

import numpy as np
import pytest

from star.hardware.network_file import NetworkFileError, load_network, network_bytes, save_network
from star.hardware.quantize import FloatNetwork, QuantizedNetwork, quantize


def actor(rng, dims):
    return [
        (
            rng.normal(0, 1 / np.sqrt(i), (o, i)).astype(np.float32),
            rng.normal(0, 0.1, o).astype(np.float32),
        )
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]


@pytest.fixture
def nets():
    rng = np.random.default_rng(0)
    layers = actor(rng, [14, 16, 16, 7])
    return layers, quantize(layers, rng.normal(0, 1, (300, 14)))


def test_round_trip_fp32_and_int16(tmp_path, nets):
    layers, qnet = nets
    p = save_network(tmp_path / "f.npz", layers, meta={"robot": "panda", "partition": 3})
    f = load_network(p)
    assert isinstance(f, FloatNetwork) and f.meta == {"robot": "panda", "partition": 3}
    assert all(
        np.array_equal(a, c) and np.array_equal(b, d)
        for (a, b), (c, d) in zip(f.layers, layers, strict=True)
    )
    p = save_network(tmp_path / "q.npz", qnet)
    q = load_network(p)
    assert isinstance(q, QuantizedNetwork)
    assert (q.weight_frac, q.bias_frac, q.input_frac, q.output_frac) == (
        qnet.weight_frac,
        qnet.bias_frac,
        qnet.input_frac,
        qnet.output_frac,
    )
    x = np.random.default_rng(1).normal(0, 1, (100, 14)).astype(np.float32)
    assert np.array_equal(q.to_core().forward(x), qnet.to_core().forward(x))
    # a core network saves too
    p2 = save_network(tmp_path / "c.npz", qnet.to_core())
    assert np.array_equal(load_network(p2).to_core().forward(x), qnet.to_core().forward(x))
    # the file needs no pickle
    with np.load(p, allow_pickle=False) as z:
        assert set(z.files) == {"W0", "b0", "W1", "b1", "W2", "b2", "meta"}
        assert z["W0"].dtype == np.int16 and json.loads(str(z["meta"]))["precision"] == "int16"


def test_pool_partition_file_loads_as_fp32(tmp_path, nets):
    layers, _ = nets
    arrays = {}
    for li, (W, b) in enumerate(layers):
        arrays[f"W{li}"], arrays[f"b{li}"] = W, b
    np.savez(tmp_path / "partition_0000.npz", **arrays)
    f = load_network(tmp_path / "partition_0000.npz")
    assert isinstance(f, FloatNetwork) and f.layer_sizes == [14, 16, 16, 7]


def rewrite(data: bytes, edit) -> bytes:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def meta_edit(**changes):
    def edit(a):
        m = json.loads(str(a["meta"]))
        m.update(changes)
        a["meta"] = np.array(json.dumps(m))

    return edit


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda a: a.pop("b1"), "'b1' is missing"),
        (lambda a: [a.pop("W2"), a.pop("b2")], "meta says 3 layers"),
        (lambda a: a.update(W1=a["W1"].astype(np.float32)), "dtype float32, expected int16"),
        (lambda a: a.update(W1=a["W1"][:, :5]), "in=5 does not match"),
        (lambda a: a.update(b0=a["b0"][:3]), "do not form a layer"),
        (lambda a: a.update(extra=np.zeros(2)), "unexpected array 'extra'"),
        (lambda a: a.update(meta=np.array("{not json")), "not valid JSON"),
        (lambda a: a.update(meta=np.array(5)), "0-d string"),
        (meta_edit(format="other"), "format is 'other'"),
        (meta_edit(version=9), "version 9"),
        (meta_edit(tanh="poly"), "'tanh' is 'poly'"),
        # a file from before the polynomial tanh unit: refused, with what to do instead
        (meta_edit(tanh="table513-q3.12-q0.15"), "quantise its float network again"),
        (meta_edit(input_frac=40), "input_frac=40"),
        (meta_edit(weight_frac=[1]), "one entry per layer"),
        (meta_edit(layer_sizes=[1, 2]), "layer_sizes"),
    ],
)
def test_bad_contents_are_clear_errors(tmp_path, nets, edit, message):
    _, qnet = nets
    p = tmp_path / "bad.npz"
    p.write_bytes(rewrite(network_bytes(qnet), edit))
    with pytest.raises(NetworkFileError) as exc:
        load_network(p)
    assert message in str(exc.value) and str(p) in str(exc.value)


def test_truncated_and_corrupted_files(tmp_path, nets):
    _, qnet = nets
    data = network_bytes(qnet)
    for cut in (10, len(data) // 2, len(data) - 5):
        p = tmp_path / f"cut{cut}.npz"
        p.write_bytes(data[:cut])
        with pytest.raises(NetworkFileError, match="truncated or corrupted"):
            load_network(p)
    flipped = bytearray(data)
    # flip bytes inside the first member's data (after its local header)
    for i in range(200, 260):
        flipped[i] ^= 0xFF
    p = tmp_path / "flipped.npz"
    p.write_bytes(bytes(flipped))
    with pytest.raises(NetworkFileError):
        load_network(p)
    with pytest.raises(NetworkFileError, match="not found"):
        load_network(tmp_path / "missing.npz")
    # a pickled object array is refused, not executed
    buf = io.BytesIO()
    np.savez(buf, W0=np.array([object()], dtype=object), b0=np.zeros(1))
    (tmp_path / "pickle.npz").write_bytes(buf.getvalue())
    with pytest.raises(NetworkFileError):
        load_network(tmp_path / "pickle.npz")
    assert zipfile.is_zipfile(io.BytesIO(data))


def test_writes_are_atomic(tmp_path, nets, monkeypatch):
    layers, qnet = nets
    p = save_network(tmp_path / "n.npz", qnet)
    before = p.read_bytes()

    import star.hardware.network_file as nf

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(nf.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        save_network(p, layers)
    assert p.read_bytes() == before  # the old file is intact
    assert [q.name for q in tmp_path.iterdir()] == ["n.npz"]  # no temp file left
