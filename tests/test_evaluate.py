"""`star eval`: success in MuJoCo physics, with the actors deployed at fp32 or int16."""

import json

import numpy as np
import pytest

from star.cli import main
from star.kinematics.robots import load_robot
from star.learning.physics import evaluate_actor, policy
from star.paths import models_dir
from star.pool import WeightPool

POOL = models_dir() / "pools" / "drv90l-8KiB-fp32-ppo-P512"


def test_int16_deployment_keeps_the_shipped_seed_on_target():
    robot = load_robot("drv90l")
    layers = WeightPool.load(POOL, robot).actor(0)
    fp = evaluate_actor(robot, layers, 512, 0, n_targets=40, seed=3)
    q = evaluate_actor(robot, layers, 512, 0, n_targets=40, seed=3, precision="int16")
    assert fp["precision"] == "fp32" and q["precision"] == "int16"
    assert fp["success"] >= 0.9 and q["success"] >= 0.9
    # the same tasks: int16 moves the flange within a millimetre of where fp32 does
    assert abs(q["median_distance_m"] - fp["median_distance_m"]) < 1e-3


def test_int16_policy_is_the_fixed_point_core():
    from star.hardware.quantize import quantize
    from star.learning.envs import calibration_observations

    robot = load_robot("drv90l")
    layers = WeightPool.load(POOL, robot).actor(0)
    obs = calibration_observations(robot, 64, seed=9).astype(np.float64)
    net = quantize(layers, calibration_observations(robot)).to_core()
    np.testing.assert_array_equal(
        policy(robot, layers, "int16")(obs), net.forward(obs.astype(np.float32))
    )
    with pytest.raises(ValueError, match="precision must be one of"):
        policy(robot, layers, "int8")


def test_star_eval_json_names_the_precision(capsys):
    args = ["eval", "--pool", str(POOL), "--partition", "0", "--targets", "10", "--json"]
    assert main([*args, "--precision", "int16"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["precision"] == "int16" and res["targets"] == 10 and res["physics"] == "mujoco"
