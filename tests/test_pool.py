"""Weight pool on disk: format, round trip, and refusal of foreign or damaged pools."""

import json

import numpy as np
import pytest
import torch

from star.hardware.sizing import layer_sizes
from star.kinematics.robots import load_robot
from star.pool import PoolError, WeightPool, layers_forward


def _layers(dof, K, seed=0):
    rng = np.random.default_rng(seed)
    return [
        (rng.standard_normal((o, i)).astype(np.float32), rng.standard_normal(o).astype(np.float32))
        for i, o in layer_sizes(dof, K)
    ]


def _pool(tmp_path, robot, P=4, K=5):
    return WeightPool.create(
        tmp_path / "pool",
        robot=robot,
        P=P,
        K=K,
        precision="fp32",
        budget_bytes=4096,
        trainer="ppo",
        train_config={"x": 1},
        seed=3,
        command="star train ...",
        task_space={"r_max": 1.0},
    )


def test_round_trip_and_forms(tmp_path):
    robot = load_robot("panda")
    pool = _pool(tmp_path, robot)
    layers = _layers(7, 5)
    pool.write_partition(2, layers, success_rate=0.99, train_seconds=1.5)
    again = WeightPool.load(tmp_path / "pool", "panda")
    assert again.finished() == [2] and not again.is_complete()
    assert again.info(2)["success_rate"] == 0.99
    got = again.actor(2)
    assert len(got) == 5
    for (W, b), (W0, b0) in zip(got, layers, strict=True):
        assert W.dtype == np.float32 and W.shape == W0.shape
        np.testing.assert_array_equal(W, W0)
        np.testing.assert_array_equal(b, b0)
    obs = np.random.default_rng(1).standard_normal((6, 14))
    with torch.no_grad():
        t = again.torch_actor(2)(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(t, layers_forward(got, obs), rtol=1e-4, atol=1e-4)
    meta = json.loads((tmp_path / "pool" / "pool.json").read_text())
    for key in (
        "robot",
        "model_sha256",
        "task_space",
        "P",
        "K",
        "precision",
        "train_config",
        "trainer",
        "seed",
        "command",
        "partitions",
    ):
        assert key in meta
    with np.load(tmp_path / "pool" / "partition_0002.npz", allow_pickle=False) as z:
        assert sorted(z.files) == sorted([f"{k}{i}" for i in range(5) for k in "Wb"])


def test_refuses_other_robot_and_model(tmp_path):
    pool = _pool(tmp_path, load_robot("panda"))
    with pytest.raises(PoolError, match="made for robot 'panda'"):
        WeightPool.load(pool.path, "drv90l")
    meta = json.loads((pool.path / "pool.json").read_text())
    meta["model_sha256"] = "0" * 64
    (pool.path / "pool.json").write_text(json.dumps(meta))
    with pytest.raises(PoolError, match="different model file"):
        WeightPool.load(pool.path, "panda")


def test_refuses_damaged_files(tmp_path):
    pool = _pool(tmp_path, load_robot("panda"))
    pool.write_partition(0, _layers(7, 5))
    f = pool.path / "partition_0000.npz"
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])  # truncated
    with pytest.raises(PoolError, match="corrupted or truncated"):
        WeightPool.load(pool.path).actor(0)
    f.unlink()
    with pytest.raises(PoolError, match="missing"):
        WeightPool.load(pool.path).actor(0)
    with pytest.raises(PoolError, match="not in pool"):
        WeightPool.load(pool.path).actor(1)
    (pool.path / "pool.json").write_text("{not json")
    with pytest.raises(PoolError, match="corrupted"):
        WeightPool.load(pool.path)
    with pytest.raises(PoolError, match="not a weight pool"):
        WeightPool.load(tmp_path)


def test_rejects_wrong_shapes(tmp_path):
    pool = _pool(tmp_path, load_robot("panda"))
    bad = _layers(7, 6)
    with pytest.raises(PoolError, match="layer 0"):
        pool.write_partition(0, bad)
    with pytest.raises(PoolError, match="actor key must be in"):
        pool.write_partition(8, _layers(7, 5))
    with pytest.raises(PoolError, match="partition 0 must be stored before its inner actor"):
        pool.write_partition(4, _layers(7, 5), r_xy_max_m=0.3)


def _edit_meta(root, fn):
    meta = json.loads((root / "pool.json").read_text())
    fn(meta)
    (root / "pool.json").write_text(json.dumps(meta))


def _sha(path):
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize(
    "attack", ["dotdot", "absolute", "symlink", "fifo", "oversize", "other-name"]
)
def test_a_pool_cannot_name_files_outside_itself(tmp_path, attack):
    """Every file a pool names is a regular file in the pool folder, named as the writer
    names it, of bounded size; anything else is a PoolError before it is read."""
    import os

    robot = load_robot("panda")
    pool = _pool(tmp_path, robot)
    pool.write_partition(1, _layers(7, 5), success_rate=1.0)
    root = tmp_path / "pool"
    outside = tmp_path / "secret.npz"
    outside.write_bytes((root / "partition_0001.npz").read_bytes())
    target = {
        "dotdot": "../secret.npz",
        "absolute": str(outside),
        "other-name": "weights.npz",
    }.get(attack)
    if target is not None:
        _edit_meta(root, lambda m: m["partitions"]["1"].update(file=target))
        with pytest.raises(PoolError, match="must name its file"):
            WeightPool.load(root, "panda")
        return
    f = root / "partition_0001.npz"
    f.unlink()
    if attack == "symlink":
        f.symlink_to(outside)
    elif attack == "fifo":
        os.mkfifo(f)
    else:
        with open(f, "wb") as fh:
            fh.truncate((64 << 20) + 1)  # sparse: no real disk used
    loaded = WeightPool.load(root, "panda")
    with pytest.raises(PoolError, match="plain file|not a regular file|larger than"):
        loaded.actor(1)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda m: m.update(P=2.5), "P must be an integer"),
        (lambda m: m.update(P=True), "P must be an integer"),
        (lambda m: m.update(P=0), "P must be an integer"),
        (lambda m: m.update(K="5"), "K must be an integer"),
        (lambda m: m.update(partitions=[1, 2]), "partitions must be an object"),
        (lambda m: m["partitions"].update({"9": m["partitions"]["1"]}), "not an index"),
        (lambda m: m["partitions"].update({"01": m["partitions"]["1"]}), "not an index"),
        (lambda m: m.update(P=1), "lists 2 partitions but P is 1"),
        (lambda m: m["partitions"]["1"].update(sha256=None), "no valid sha256"),
    ],
)
def test_pool_metadata_is_checked_before_it_is_trusted(tmp_path, edit, message):
    robot = load_robot("panda")
    pool = _pool(tmp_path, robot)
    pool.write_partition(1, _layers(7, 5), success_rate=1.0)
    pool.write_partition(3, _layers(7, 5), success_rate=1.0)
    _edit_meta(tmp_path / "pool", edit)
    with pytest.raises(PoolError, match=message):
        WeightPool.load(tmp_path / "pool", "panda")


def test_deep_json_and_a_truncated_npz_with_a_fixed_sha_are_pool_errors(tmp_path):
    robot = load_robot("panda")
    pool = _pool(tmp_path, robot)
    pool.write_partition(1, _layers(7, 5), success_rate=1.0)
    root = tmp_path / "pool"
    f = root / "partition_0001.npz"
    f.write_bytes(f.read_bytes()[:200])  # truncated, and the sha "fixed up" to match
    _edit_meta(root, lambda m: m["partitions"]["1"].update(sha256=_sha(f)))
    with pytest.raises(PoolError, match="cannot be read"):
        WeightPool.load(root, "panda").actor(1)
    (root / "pool.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(PoolError, match="nested too deeply|not valid JSON"):
        WeightPool.load(root, "panda")


WRITER = r"""
import sys, types
import numpy as np
from star.pool import WeightPool
from star.hardware.sizing import layer_sizes

root, seed = sys.argv[1], int(sys.argv[2])
robot = types.SimpleNamespace(
    name="panda", ref="panda", dof=7, model_path="panda.xml", model_sha256="x" * 64)
try:
    pool = WeightPool.load(root, check_model=False)
except Exception:
    pool = WeightPool.create(root, robot=robot, P=3, K=5, precision="fp32", budget_bytes=1,
                             trainer="t", train_config={}, seed=0, command="c", task_space={})
rng = np.random.default_rng(seed)
print("ready", flush=True)
while True:  # rewrite partitions until killed
    i = int(rng.integers(0, 3))
    layers = [(rng.standard_normal((o, n)), rng.standard_normal(o)) for n, o in layer_sizes(7, 5)]
    pool.write_partition(i, layers, success_rate=float(rng.random()))
"""


def test_killing_a_pool_writer_at_random_points_loses_nothing(tmp_path):
    """SIGKILL while partitions are rewritten, many times: after each kill every
    partition pool.json names loads with its sha256, and the next writer's clean-up
    leaves no stray file."""
    import os
    import signal
    import subprocess
    import sys
    import time

    root = tmp_path / "pool"
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    rng = np.random.default_rng(0)
    seen = 0
    for k in range(25):
        proc = subprocess.Popen(
            [sys.executable, str(script), str(root), str(k)], stdout=subprocess.PIPE, text=True
        )
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(float(rng.uniform(0.0, 0.05)))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        pool = WeightPool.load(root, check_model=False)
        for i in pool.finished():  # raises PoolError on a torn pair
            assert len(pool.actor(i)) == 5
        seen += len(pool.finished())
        pool.remove_strays()
        named = {pool.info(i)["file"] for i in pool.finished()}
        left = {f.name for f in root.iterdir()} - named - {"pool.json"}
        assert not left, left
    assert seen > 0


def test_an_inner_actor_is_stored_selected_and_survives_rewrites(tmp_path):
    """A split sector's second actor (key P + i): its own file pair, picked by the
    selector for the sector's targets nearer than its radius to the z axis."""
    pool = _pool(tmp_path, load_robot("panda"))  # P = 4
    for i in range(4):
        pool.write_partition(i, _layers(7, 5, i), success_rate=0.5)
    with pytest.raises(PoolError, match="r_xy_max_m"):
        pool.write_partition(6, _layers(7, 5, 9), success_rate=0.9)
    pool.write_partition(6, _layers(7, 5, 9), success_rate=0.9, r_xy_max_m=0.35)
    assert pool.finished_keys() == [0, 1, 2, 3, 6] and pool.inner_radii() == {2: 0.35}
    assert pool.info(6)["file"] == "partition_0002.inner.npz"
    np.testing.assert_array_equal(pool.actor(6)[0][0], _layers(7, 5, 9)[0][0])
    # rewriting the sector's own actor keeps the inner one; rewriting the inner one
    # switches to its other name and removes the old file
    pool.write_partition(2, _layers(7, 5, 3), success_rate=0.6)
    assert pool.info(6)["success_rate"] == 0.9 and pool.info(2)["success_rate"] == 0.6
    pool.write_partition(6, _layers(7, 5, 4), success_rate=0.95, r_xy_max_m=0.35)
    assert pool.info(6)["file"] == "partition_0002.inner.b.npz"
    assert not (pool.path / "partition_0002.inner.npz").exists()
    # sector 2 of 4 spans azimuth [pi, 3 pi / 2) (phi = atan2(x, y))
    u = np.array([np.sin(1.25 * np.pi), np.cos(1.25 * np.pi), 0.0])
    z = np.array([0.0, 0.0, 0.4])
    pts = np.array([0.2 * u + z, 0.6 * u + z, 0.349 * u, 0.351 * u, [0.2, 0.3, 0.1]])
    assert pool.select(pts).tolist() == [6, 2, 6, 2, 0]
    assert pool.select(pts[0]) == 6 and isinstance(pool.select(pts[0]), int)
    # a stray inner file goes, the named one stays; reloading checks the record
    (pool.path / "partition_0001.inner.npz").write_bytes(b"x")
    assert pool.remove_strays() == ["partition_0001.inner.npz"]
    reloaded = WeightPool.load(pool.path)
    np.testing.assert_array_equal(reloaded.actor(6)[0][0], _layers(7, 5, 4)[0][0])
    _edit_meta(pool.path, lambda m: m["partitions"]["2"]["inner"].pop("r_xy_max_m"))
    with pytest.raises(PoolError, match="inner actor needs r_xy_max_m"):
        WeightPool.load(pool.path)
    _edit_meta(pool.path, lambda m: m["partitions"]["2"].update(inner={"file": "x.npz"}))
    with pytest.raises(PoolError, match="inner actor must name its file"):
        WeightPool.load(pool.path)
    with pytest.raises(PoolError, match="an inner actor for partition 1 is not in pool"):
        pool.info(5)
