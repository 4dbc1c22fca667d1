"""Which arm family reaches the targets of a DRV90L sector behind the base.

    python experiments/scripts/arm_families.py 372 376 380 384 [--P 512] [--split]

Per sector: 600 targets drawn as training draws them (star.kinematics.task_space.sample_targets),
each solved by projected gradient IK on the joints (Adam, cosine lr, 1,200 steps, 3
restarts) with joint 1 held to one family's window: "side" (within 20 degrees of the
nearer joint-1 limit) or "back" (within 25 degrees of the needed angle + pi). Prints the
share each family reaches within 2 mm / 5 mm and the union. --split also prints the
share reached by "side inside r_xy < cut, back outside" for cuts at the 10th-70th
percentile of the targets' horizontal distance from the base axis.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import torch

from star.kinematics.robots import load_robot
from star.kinematics.task_space import sample_targets


def solve(robot, targets, q1_lo, q1_hi, q0, iters=1200, restarts=3):
    """Smallest distance (m) to each target with joint 1 held to [q1_lo, q1_hi]."""
    lo, hi = (torch.as_tensor(a).clone() for a in robot.joint_limits)
    lo[0], hi[0] = max(q1_lo, float(lo[0])), min(q1_hi, float(hi[0]))
    T = torch.as_tensor(targets)
    best = torch.full((len(T),), 9.0, dtype=torch.float64)
    for rs in range(restarts):
        g = np.random.default_rng(rs)
        start = np.clip(q0 + g.normal(0, 0.5, (len(T), robot.dof)), lo.numpy(), hi.numpy())
        q = torch.as_tensor(start).requires_grad_(True)
        opt = torch.optim.Adam([q], lr=0.05)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, iters, 1e-4)
        for _ in range(iters):
            loss = (robot.fk(q) - T).norm(dim=-1).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            with torch.no_grad():
                q.copy_(torch.maximum(torch.minimum(q, hi), lo))
        with torch.no_grad():
            best = torch.minimum(best, (robot.fk(q) - T).norm(dim=-1))
    return best.numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sectors", type=int, nargs="+")
    ap.add_argument("--P", type=int, default=512)
    ap.add_argument("--targets", type=int, default=600)
    ap.add_argument("--split", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    robot = load_robot("drv90l")
    lo = robot.joint_limits[0]
    for i in args.sectors:
        tar, _ = sample_targets(robot, args.P, i, args.targets, np.random.default_rng(5))
        psi = 90.0 - math.degrees((i + 0.5) * 2 * math.pi / args.P)  # the yaw that points
        back = np.zeros(robot.dof)
        back[0] = math.radians(psi + 180 if psi < 0 else psi - 180)
        back[1], back[2] = -1.2, -1.5  # leaning back, elbow folded
        f_back = solve(robot, tar, back[0] - math.radians(25), back[0] + math.radians(25), back)
        side = np.zeros(robot.dof)
        side[0] = lo[0] if psi < 0 else robot.joint_limits[1][0]
        f_side = solve(robot, tar, side[0] - 0.35, side[0] + 0.35, side)
        both = np.minimum(f_side, f_back)
        print(
            f"sector {i} (yaw {psi:.1f} deg): side {np.mean(f_side <= 0.002):.3f} / "
            f"{np.mean(f_side <= 0.005):.3f}, back {np.mean(f_back <= 0.002):.3f} / "
            f"{np.mean(f_back <= 0.005):.3f}, union {np.mean(both <= 0.002):.3f} / "
            f"{np.mean(both <= 0.005):.3f} (2 mm / 5 mm)",
            flush=True,
        )
        if args.split:
            rxy = np.hypot(tar[:, 0], tar[:, 1])
            for cut in np.percentile(rxy, [10, 20, 30, 40, 50, 60, 70]):
                inner = rxy < cut
                ok = np.where(inner, f_side <= 0.005, f_back <= 0.005)
                print(
                    f"  side inside r_xy < {cut:.3f} m ({inner.mean():.2f}), back outside: "
                    f"{ok.mean():.3f}"
                )


if __name__ == "__main__":
    main()
