"""Helpers the test files share: small random actors and pools."""

import numpy as np
import pytest

from star.hardware.sizing import layer_sizes
from star.pool import WeightPool


def random_actor(dof, K, seed, scale=0.1):
    """[(W (out, in), b)] x 5 of an actor of width K, N(0, scale) weights, zero biases."""
    rng = np.random.default_rng(seed)
    return [
        (scale * rng.standard_normal((o, i)).astype(np.float32), np.zeros(o, np.float32))
        for i, o in layer_sizes(dof, K)
    ]


def new_pool(path, robot, P, K, budget_bytes=4096, partitions=(), scale=0.1):
    """A fresh fp32 pool at `path` with random actors in `partitions`."""
    pool = WeightPool.create(
        path,
        robot=robot,
        P=P,
        K=K,
        precision="fp32",
        budget_bytes=budget_bytes,
        trainer="test",
        train_config={},
        seed=0,
        command="test",
        task_space={},
    )
    for i in partitions:
        pool.write_partition(i, random_actor(robot.dof, K, i, scale), success_rate=0.0)
    return pool


@pytest.fixture
def make_pool():
    return new_pool
