"""The Python API over a pool (star.load_pool, star.PoolPolicy) and `star render`."""

import numpy as np
import pytest

import star
from star.cli import main
from star.deploy.runtime import MissingPartitionError
from star.kinematics.task_space import partition_of, sample_targets

POOL = "panda-32KiB-fp32-ppo-P128"


@pytest.fixture(scope="module")
def pol():
    return star.PoolPolicy.load(POOL)


def test_predict_one_and_a_batch_are_the_partition_actors(pol):
    from star.learning.envs import observation
    from star.pool import layers_forward

    robot = pol.robot
    rng = np.random.default_rng(0)
    tar = np.vstack([sample_targets(robot, 128, i, 1, rng)[0] for i in (3, 50, 3, 99)])
    q = pol.predict(tar)
    assert q.shape == (4, 7)
    lo, hi = robot.joint_limits
    assert np.all(q >= lo) and np.all(q <= hi)
    # one target = its batch row (float64; BLAS may round a batch differently: 1e-12)
    np.testing.assert_allclose(pol.predict(tar[1]), q[1], rtol=0, atol=1e-12)
    i = int(partition_of(tar[2], 128))
    home = np.broadcast_to(robot.q_home, (1, 7))
    want = robot.clip_q(
        layers_forward(pol.pool.actor(i), observation(home, robot.fk(home), tar[2:3]))
    )
    np.testing.assert_allclose(q[2], want[0], rtol=0, atol=1e-12)
    # the closed loop reaches most targets within 5 mm (the pool's measured success is 0.986)
    big = np.vstack(
        [sample_targets(robot, 128, int(i), 1, rng)[0] for i in rng.integers(0, 128, 200)]
    )
    _, d, used = pol.reach(big)
    assert np.mean(d <= 0.005) > 0.95 and used.min() >= 1 and used.max() <= 15


def test_int16_predictions_stay_close_to_fp32(pol):
    q16 = star.PoolPolicy(pol.pool, "int16")
    tar, _ = sample_targets(pol.robot, 128, 7, 50, np.random.default_rng(1))
    assert np.max(np.abs(q16.predict(tar) - pol.predict(tar))) < 0.02  # rad


def test_bad_targets_and_missing_partitions_are_clear_errors(pol, tmp_path):
    for bad in ([1.0, 2.0], [[np.nan, 0, 0]], np.zeros((2, 4))):
        with pytest.raises(ValueError, match="targets must be"):
            pol.predict(bad)
    with pytest.raises(ValueError, match="precision"):
        star.PoolPolicy(pol.pool, "int8")
    from conftest import new_pool

    part = new_pool(tmp_path / "p", pol.robot, P=4, K=4)
    with pytest.raises(MissingPartitionError, match="not trained"):
        star.PoolPolicy(part).predict([0.3, 0.3, 0.4])


def test_star_render_writes_a_gif_of_the_arm_moving(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "reach.gif"
    args = ["render", "--pool", POOL, "--targets", "2", "--fps", "5", "--seconds", "0.6"]
    assert main(args + ["--width", "96", "--height", "64", "-o", str(out)]) == 0
    assert "final distances (mm)" in capsys.readouterr().out
    gif = Image.open(out)
    assert gif.size == (96, 64) and gif.n_frames == 6
    gif.seek(0)
    first = np.asarray(gif.convert("RGB"), dtype=int)
    gif.seek(5)
    assert np.abs(np.asarray(gif.convert("RGB"), dtype=int) - first).mean() > 0.1
    assert main(["render", "--pool", POOL, "-o", str(tmp_path / "x.mp4")]) == 2
    assert ".gif" in capsys.readouterr().err


def test_readme_python_examples_run():
    """The README's Python and Gymnasium examples, executed as written."""
    import re
    from pathlib import Path

    readme = Path(__file__).resolve().parents[1] / "README.md"
    if not readme.is_file():
        pytest.skip("needs the source tree's README.md")
    text = readme.read_text().split("## Using a pool from Python", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 2
    robot = star.load_robot("panda")
    ns = {"targets": robot.fk(robot.sample_q(5, np.random.default_rng(0)))}
    exec(blocks[0], ns)
    assert ns["qs"].shape == (len(ns["targets"]), 7) and ns["trace"].inferences >= 1
    import gymnasium

    ns = {"gymnasium": gymnasium, "q": ns["q"]}
    exec(blocks[1], ns)
    assert ns["frame"].shape == (360, 480, 3) and "is_success" in ns["info"]
