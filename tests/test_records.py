"""The typed records (star.records): every shipped pool.json and network file reads back
into its record and dumps byte-identical, and the one validator names what is wrong."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from star.hardware.network_file import load_meta as load_network_meta
from star.hardware.network_file import load_network, network_bytes
from star.hardware.sizing import layer_sizes
from star.kinematics.robots import load_robot
from star.layers import npz_arrays
from star.pool import (
    InnerRecord,
    PartitionRecord,
    PoolError,
    PoolMeta,
    TransferRecord,
    WeightPool,
    load_meta,
)
from star.records import COUNT, RATE, Record, int_in, spec

ROOT = Path(__file__).resolve().parents[1]
POOL_FILES = sorted(ROOT.glob("models/pools/*/pool.json")) + sorted(
    ROOT.glob("experiments/pools/*/pool.json")
)
NETWORK_FILES = sorted(ROOT.glob("models/baselines/*.npz"))


def test_the_shipped_files_are_there():
    assert len(list(ROOT.glob("models/pools/*/pool.json"))) >= 8 and len(NETWORK_FILES) >= 10


@pytest.mark.parametrize("path", POOL_FILES, ids=lambda p: p.parent.name)
def test_every_pool_json_round_trips_byte_identical(path):
    data = path.read_bytes()
    meta = load_meta(path)
    assert isinstance(meta, PoolMeta) and len(meta.partitions) <= meta.P
    assert all(isinstance(e, PartitionRecord) for e in meta.partitions.values())
    assert all(isinstance(e.inner, InnerRecord) for e in meta.partitions.values() if e.inner)
    doc = meta.to_dict()
    # the same keys in the same order, at every depth, and the same bytes (older pools
    # were written with two spaces per level, newer ones with one)
    assert json.dumps(doc) == json.dumps(json.loads(data))
    indent = 1 if data.startswith(b'{\n "') else 2
    assert (json.dumps(doc, indent=indent) + "\n").encode() == data


@pytest.mark.parametrize("path", NETWORK_FILES, ids=lambda p: p.name)
def test_every_network_file_round_trips_byte_identical(path):
    data = path.read_bytes()
    arrays = npz_arrays(data)
    stored = str(arrays["meta"])
    meta = load_network_meta(arrays)
    assert meta is not None and meta.layers == len(meta.layer_sizes or []) - 1
    assert json.dumps(meta.to_dict(), sort_keys=True) == stored
    assert network_bytes(load_network(path)) == data


def test_typed_fields_and_extra_keys():
    meta = load_meta(ROOT / "models/pools/drv90l-8KiB-fp32-ppo-P512/pool.json")
    assert (meta.robot, meta.P, meta.precision) == ("drv90l", 512, "fp32")
    e = meta.actor(0)
    assert e is not None and e.file.startswith("partition_0000") and len(e.sha256) == 64
    inner = [i for i, e in meta.partitions.items() if e.inner is not None]
    for i in inner:
        assert meta.actor(meta.P + i) is meta.partitions[i].inner
        assert 0 < meta.partitions[i].inner.r_xy_max_m < 1  # type: ignore[union-attr]
    # keys the record does not declare are kept, in place
    assert list(meta.to_dict()) == list(
        json.loads((ROOT / "models/pools/drv90l-8KiB-fp32-ppo-P512/pool.json").read_text())
    )


def test_a_new_field_is_written_after_the_ones_read():
    doc = {"file": "partition_0001.npz", "sha256": "0" * 64, "notes": {"x": 1}}
    e = PartitionRecord.from_dict(doc, "pool.json")
    e.success_rate = 0.5
    assert list(e.to_dict()) == ["file", "sha256", "notes", "success_rate"]
    assert e.extra == {"notes": {"x": 1}}


def test_the_validator_names_the_file_the_field_and_the_value():
    @dataclass(kw_only=True)
    class Thing(Record):
        n: int = spec(int_in(1, 9), required=True)
        count: int | None = spec(COUNT)
        rate: float | None = spec(RATE)

    with pytest.raises(ValueError, match=r"^f.json lacks the field 'n'$"):
        Thing.from_dict({}, "f.json")
    with pytest.raises(ValueError, match=r"^f.json: n must be an integer in \[1, 9\], got True$"):
        Thing.from_dict({"n": True}, "f.json")
    with pytest.raises(PoolError, match=r"^f.json: thing's rate must be a number in \[0, 1\]"):
        Thing.from_dict({"n": 2, "rate": 1.5}, "f.json", "thing's ", PoolError)
    with pytest.raises(ValueError, match="expected an object, got list"):
        Thing.from_dict([], "f.json")
    t = Thing.from_dict({"n": 2, "rate": None, "z": [1]}, "f.json")
    assert (t.n, t.count, t.rate, t.extra) == (2, None, None, {"z": [1]})
    assert t.to_dict() == {"n": 2, "rate": None, "z": [1]}
    assert Record().to_dict() == {}


def test_pool_meta_refuses_what_the_loader_refused():
    doc = json.loads((ROOT / "models/pools/panda-32KiB-fp32-ppo-search/pool.json").read_text())
    bad = json.loads(json.dumps(doc))
    bad["partitions"]["0"]["success_rate"] = 2.0
    with pytest.raises(PoolError, match="partition 0's success_rate must be a number in"):
        PoolMeta.from_dict(bad, "pool.json", error=PoolError)
    bad = json.loads(json.dumps(doc))
    bad["evaluations"] = [5]
    with pytest.raises(PoolError, match="evaluation 0 must be an object, got 5"):
        PoolMeta.from_dict(bad, "pool.json", error=PoolError)
    bad = json.loads(json.dumps(doc))
    bad["dof"] = 700
    with pytest.raises(PoolError, match=r"dof must be an integer in \[1, 64\], got 700"):
        PoolMeta.from_dict(bad, "pool.json", error=PoolError)


def test_the_transfer_record():
    meta = load_meta(ROOT / "models/pools/drv90l-8KiB-fp32-ppo-P512/pool.json")
    t = meta.transfer
    assert isinstance(t, TransferRecord) and t.seeds == [0, 373]
    assert t.requested["seeds"] == "auto" and len(t.turned_seed0_kinematic_success or []) > 0
    doc = json.loads((ROOT / "models/pools/drv90l-8KiB-fp32-ppo-P512/pool.json").read_text())
    doc["transfer"]["seeds"] = [0, "x"]
    with pytest.raises(PoolError, match="transfer's seeds must be a list of integers or null"):
        PoolMeta.from_dict(doc, "pool.json", error=PoolError)
    del doc["transfer"]["requested"]
    with pytest.raises(PoolError, match="pool.json lacks the field transfer's 'requested'"):
        PoolMeta.from_dict(doc, "pool.json", error=PoolError)


def test_save_meta_checks_the_document_as_written(tmp_path):
    """A NaN is written as null (star.files.atomic_write_json), so it passes as null; a
    value the reader would refuse is refused before anything is written."""
    robot = load_robot("panda")
    pool = WeightPool.create(
        tmp_path / "pool",
        robot=robot,
        P=4,
        K=5,
        precision="fp32",
        budget_bytes=1 << 15,
        trainer="t",
        train_config={},
        seed=0,
        command="star train",
        task_space={},
    )
    pool.meta["train_wall_seconds_this_run"] = float("nan")
    pool.meta["later_commands"] = ("star train --only 1",)
    pool.save_meta()
    again = load_meta(tmp_path / "pool" / "pool.json")
    assert again.train_wall_seconds_this_run is None
    assert again.later_commands == ["star train --only 1"]
    before = (tmp_path / "pool" / "pool.json").read_bytes()
    pool.meta["rho"] = 3.0
    with pytest.raises(PoolError, match=r"rho must be a number in \[0, 1\] or null, got 3.0"):
        pool.save_meta()
    assert (tmp_path / "pool" / "pool.json").read_bytes() == before


def test_write_partition_checks_the_record_before_it_writes(tmp_path):
    robot = load_robot("panda")
    pool = WeightPool.create(
        tmp_path / "pool",
        robot=robot,
        P=4,
        K=5,
        precision="fp32",
        budget_bytes=1 << 15,
        trainer="t",
        train_config={},
        seed=0,
        command="star train",
        task_space={},
    )
    layers = [(np.zeros((o, i), np.float32), np.zeros(o, np.float32)) for i, o in layer_sizes(7, 5)]
    before = sorted(p.name for p in (tmp_path / "pool").iterdir())
    with pytest.raises(PoolError, match="partition 1's success_rate must be a number in"):
        pool.write_partition(1, layers, success_rate=2.0)
    assert sorted(p.name for p in (tmp_path / "pool").iterdir()) == before
    assert pool.meta["partitions"] == {}
    pool.write_partition(1, layers, success_rate=1.0, candidates=({"partition": 0},))
    assert load_meta(tmp_path / "pool" / "pool.json").partitions[1].candidates == [{"partition": 0}]
