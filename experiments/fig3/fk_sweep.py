"""Fig. 3, the FK line: the smallest whole-task-space actor per DoF, by a sweep over K.

For each set-up (the DRV90L with one joint locked, 5 DoF; the DRV90L, 6; the Panda, 7;
two DRV90L arms with two joints locked on each, 8) and each width K, one actor of the
paper's shape (4 x K tanh, no partitions, P = 1) is trained by gradient descent through
the FK (star.learning.fk_trainer's loss, one shot) for a fixed number of steps, then
checked on 5,000 held-out tasks: success = every end effector within 5 mm after one
inference from a random start (kinematic, as the trainers' own checks).

The dual arm: one network for the pair. Its input is the two arms' Eq. (2) states side
by side, [q_L (4), p_L (3), t_L (3), d_L, q_R (4), p_R (3), t_R (3), d_R] (22 values), its
output the 8 joint targets; a task is a target for each arm, each drawn from that arm's
whole task space, and it succeeds when both are reached. (The arms are independent, so
their relative placement does not change what the network must learn; each arm's
positions are in its own base frame.)

Writes one JSON record per (set-up, K) to --out (resumable: done points are skipped) and
prints a line per point. Usage (about 2 h on one core for the default grid):

    python experiments/fig3/fk_sweep.py --out models/fig3/fk_sweep.json

`--backend ray [--address HEAD:PORT]` trains each point as a Ray task of --threads CPUs
(star.learning.ray_backend.RayTasks), as many at once as the cluster has room for; this
process writes each record as it arrives (in the order they finish), and a point trains
the same weights either way.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from star.hardware.sizing import BYTES_PER_PARAM
from star.kinematics.robots import Robot, load_robot
from star.learning.actor import mlp

SETUPS: dict[str, list[str]] = {
    "drv90l-5dof": ["drv90l-5dof"],
    "drv90l": ["drv90l"],
    "panda": ["panda"],
    "drv90l-dual-8dof": ["drv90l-4dof", "drv90l-4dof"],
}
TAU = 0.005


def mlp_params(n_in: int, K: int, n_out: int) -> int:
    """Weights + biases of the 4 x K tanh MLP."""
    dims = [n_in, K, K, K, K, n_out]
    return sum(a * b + b for a, b in zip(dims[:-1], dims[1:], strict=True))


def draw(arms: list[Robot], n: int, rng: np.random.Generator) -> tuple[torch.Tensor, list]:
    """n tasks: observations (n, sum(dof + 8)) float32 and each arm's targets (n, 3)."""
    obs, targets = [], []
    for r in arms:
        q0 = r.sample_q(n, rng)
        p0 = r.fk(q0)
        t = r.fk(r.sample_q(n, rng))
        d = np.linalg.norm(p0 - t, axis=1, keepdims=True)
        obs.append(np.hstack([q0, p0, t, d]))
        targets.append(torch.as_tensor(t, dtype=torch.float32))
    return torch.as_tensor(np.hstack(obs), dtype=torch.float32), targets


class WholeSpaceActor(torch.nn.Module):
    """Normalised input -> 4 x K tanh -> joint targets (rad) for every arm, in order."""

    def __init__(self, arms: list[Robot], K: int, sample_obs: torch.Tensor) -> None:
        super().__init__()
        lo = np.concatenate([r.joint_limits[0] for r in arms])
        hi = np.concatenate([r.joint_limits[1] for r in arms])
        self.register_buffer("mean", sample_obs.mean(0))
        self.register_buffer("std", sample_obs.std(0).clamp_min(1e-6))
        self.register_buffer("centre", torch.as_tensor((lo + hi) / 2, dtype=torch.float32))
        self.register_buffer("half_range", torch.as_tensor((hi - lo) / 2, dtype=torch.float32))
        self.net = mlp(sample_obs.shape[1], K, len(lo), out_gain=0.01)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.centre + self.half_range * self.net((obs - self.mean) / self.std)


def distances(arms: list[Robot], q: torch.Tensor, targets: list[torch.Tensor]) -> torch.Tensor:
    """(n, arms) distance (m) of each arm's flange, joints clipped to the limits."""
    out, k = [], 0
    for r, t in zip(arms, targets, strict=True):
        qa = r.clip_q(q[:, k : k + r.dof])
        out.append(torch.linalg.norm(r.fk(qa) - t, dim=1))
        k += r.dof
    return torch.stack(out, 1)


def train_point(arms: list[Robot], K: int, steps: int, seed: int) -> dict:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    norm_obs, _ = draw(arms, 20_000, rng)
    actor = WholeSpaceActor(arms, K, norm_obs)
    opt = torch.optim.Adam(actor.net.parameters(), lr=3e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps, eta_min=1e-5)
    t0 = time.monotonic()
    for _ in range(steps):
        obs, targets = draw(arms, 4096, rng)
        q = actor(obs)
        lo, hi = actor.centre - actor.half_range, actor.centre + actor.half_range
        over = torch.relu(q - hi) + torch.relu(lo - q)
        loss = distances(arms, q, targets).sum(1).mean() + over.mean() ** 2
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
    seconds = time.monotonic() - t0
    obs, targets = draw(arms, 5000, np.random.default_rng(10_000 + seed))
    with torch.no_grad():
        d = distances(arms, actor(obs), targets)
    worst = d.max(1).values.numpy()
    n_in, n_out = obs.shape[1], sum(r.dof for r in arms)
    params = mlp_params(n_in, K, n_out)
    return {
        "K": K,
        "inputs": n_in,
        "outputs": n_out,
        "params": params,
        "bytes_fp32": params * BYTES_PER_PARAM["fp32"],
        "steps": steps,
        "train_seconds": round(seconds, 1),
        "success": float((worst <= TAU).mean()),
        "median_distance_mm": float(np.median(worst) * 1000),
        "eval_tasks": 5000,
        "seed": seed,
    }


def point(name: str, K: int, steps: int, seed: int, threads: int) -> dict:
    """The record of one sweep point (on whichever machine runs it)."""
    torch.set_num_threads(threads)
    arms = [load_robot(a) for a in SETUPS[name]]
    rec = {"setup": name, "dof": sum(r.dof for r in arms), "trainer": "fk"}
    rec.update(train_point(arms, K, steps, seed))
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="JSON file (resumable)")
    ap.add_argument("--setups", nargs="+", default=list(SETUPS), choices=list(SETUPS))
    ap.add_argument("--widths", nargs="+", type=int, default=[32, 64, 128, 256])
    ap.add_argument("--steps", type=int, default=6000, help="Adam steps per point")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--backend", choices=("process", "ray"), default="process")
    ap.add_argument("--address", default=None, help="--backend ray: the cluster's HEAD:PORT")
    args = ap.parse_args()
    if args.address is not None and args.backend != "ray":
        ap.error("--address is for --backend ray")
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    doc = json.loads(out.read_text()) if out.is_file() else {"points": []}
    cmd = "python experiments/fig3/fk_sweep.py " + " ".join(
        f"--{k} {' '.join(map(str, v)) if isinstance(v, list) else v}"
        for k, v in vars(args).items()
        if k not in ("threads", "backend", "address")  # where it runs, not what
    )
    doc["commands"] = [c for c in doc.get("commands", [doc.get("command")]) if c] + [cmd]
    doc.pop("command", None)
    done = {(p["setup"], p["K"], p["steps"], p["seed"]) for p in doc["points"]}
    todo = [
        (name, K)
        for name in args.setups
        for K in args.widths
        if (name, K, args.steps, args.seed) not in done
    ]

    def store(rec: dict) -> None:
        doc["points"].append(rec)
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
        os.replace(tmp, out)
        print(
            f"{rec['setup']:18s} dof {rec['dof']} K {rec['K']:4d} {rec['bytes_fp32']:9d} B  "
            f"success {rec['success']:.3f}  median {rec['median_distance_mm']:.2f} mm  "
            f"{rec['train_seconds']:.0f} s",
            flush=True,
        )

    if args.backend == "ray":
        on_ray(todo, args, store)
    else:
        for name, K in todo:
            store(point(name, K, args.steps, args.seed, args.threads))
    print(f"wrote {out} ({len(doc['points'])} points)", flush=True)


def on_ray(todo: list[tuple[str, int]], args: argparse.Namespace, store) -> None:
    """Each point a Ray task of --threads CPUs, at most the cluster's room at once; store
    each record as it arrives. A point that fails for good is named at the end, after
    every other one is stored (a rerun trains only what is missing)."""
    from star.learning.ray_backend import RayTasks, TaskFailed

    tasks = RayTasks(point, args.address, cpus=args.threads)
    failed = []
    try:
        waiting = list(todo)
        while waiting or tasks.running:
            while waiting and tasks.running < tasks.slots:
                name, K = waiting.pop(0)
                tasks.submit((name, K), name, K, args.steps, args.seed, args.threads)
            try:
                store(tasks.wait()[1])
            except TaskFailed as exc:
                print(f"failed: {exc}", flush=True)
                failed.append(exc)
    finally:
        tasks.close()
    if failed:
        raise SystemExit(f"{len(failed)} point(s) failed; run the same command again")


if __name__ == "__main__":
    main()
