"""How many targets change key under the exact selector (docs/embedded.md), against the
former one: floor(atan2(x, y) / (2 pi / P)) in libm double, and hypot(x, y) < r for the
inner actors. Prints one line per pool and target set; expected: 0 everywhere.

    python cpp/embedded/selector_changes.py
"""

import numpy as np

from star.catalog import resolve_pool
from star.kinematics.robots import load_robot
from star.kinematics.task_space import azimuth, sample_targets
from star.pool import WeightPool

POOLS = ["drv90l-8KiB-fp32-ppo-P512", "panda-32KiB-fp32-ppo-P128", "ur5e-32KiB-fp32-ppo-P128"]


def old_select(pool: WeightPool, xyz: np.ndarray) -> np.ndarray:
    P = pool.P
    part = np.minimum(np.floor(azimuth(xyz) / (2 * np.pi / P)), P - 1).astype(np.int64)
    keys = part.copy()
    for i, r in pool.inner_radii().items():
        keys[(part == i) & (np.hypot(xyz[:, 0], xyz[:, 1]) < r)] += P
    return keys


def main() -> None:
    box = np.random.default_rng(0).uniform(-1.2, 1.2, (100_000, 3))
    for name in POOLS:
        pool = WeightPool.load(resolve_pool(name), check_model=False)
        robot = load_robot(pool.robot_name)
        # the whole-space evaluation's targets (star eval: seed 2024, 2000 targets)
        ev, _ = robot.sample_reachable(2000, np.random.default_rng([2024, 98]))
        big, _ = robot.sample_reachable(100_000, np.random.default_rng(5))
        per = np.concatenate(
            [
                sample_targets(robot, pool.P, i, 20, np.random.default_rng(i))[0]
                for i in range(pool.P)
            ]
        )
        sets = (("box", box), ("evaluation", ev), ("reachable", big), ("per partition", per))
        for what, t in sets:
            new, old = np.asarray(pool.select(t)), old_select(pool, t)
            print(f"{name}: {what}: {int((new != old).sum())} of {len(t)} targets change key")


if __name__ == "__main__":
    main()
