"""Share of each arm's sampled task space below its base plane (z < 0), and whether its
model has collisions: what the shipped pools assume (README, "What the models assume").

    python experiments/scripts/below_base_plane.py [--samples 200000] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

import star


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print("robot   below z=0   collision geoms")
    for name in star.ROBOT_NAMES:
        robot = star.load_robot(name, floor=None)
        x = robot.fk(robot.sample_q(args.samples, np.random.default_rng(args.seed)))
        m = robot.model
        colliding = int(np.sum((m.geom_contype != 0) | (m.geom_conaffinity != 0)))
        print(f"{name:7} {np.mean(x[:, 2] < 0) * 100:8.1f} %   {colliding}")


if __name__ == "__main__":
    main()
