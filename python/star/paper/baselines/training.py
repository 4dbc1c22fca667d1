"""Training the baselines' relative networks (through the FK or by PPO) and the
``python -m star.paper.baselines`` command line (see star.paper.baselines)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from star.layers import Layers
from star.paper.baselines.controllers import (
    RELATIVE_MAX_STEP,
    RELATIVE_STEPS,
    heuristic_width,
    kinematic_rollout,
)
from star.paper.baselines.storage import load_network, save_network
from star.provenance import recorded_command

if TYPE_CHECKING:
    from star.kinematics.robots import Robot
    from star.learning.jobs import RobotFile

KINDS = (
    "memrich",
    "memrich-ppo",
    "rel-p0of32",
    "rel-p0of32-ppo",
    "abs-p0of32",
    "heuristic-ppo",
)


@dataclass
class RelativeConfig:
    """Training of one relative-mapping network through the differentiable FK."""

    K: int = 128
    max_step: float = RELATIVE_MAX_STEP
    unroll: int = 8  # steps per task the loss looks at
    batch_size: int = 1024
    steps: int = 3000
    max_seconds: float = 300.0
    learning_rate: float = 2e-3
    lr_final: float = 1e-5
    near_frac: float = 0.5  # share of tasks that start near their target (fine control)
    near_sigma: float = 0.15  # rad, joint-space spread of such starts
    P: int = 1  # partitions of the start / target region (P = 1: whole task space)
    start_partition: int | None = None  # None: starts anywhere
    target_partition: int | None = None  # None: targets anywhere
    seed: int = 0
    tau: float = 0.005
    eval_tasks: int = 2048  # held-out tasks of the kinematic 50-step check
    bank_size: int = 50_000  # targets drawn once, sampled from with replacement

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _draw(
    robot: Robot, cfg: RelativeConfig, n: int, which: int | None, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    from star.kinematics.task_space import sample_targets

    if which is None:
        q = robot.sample_q(n, rng)
        return robot.fk(q), q
    return sample_targets(robot, cfg.P, which, n, rng)


def _relative_actor(robot: Robot, K: int, max_step: float, obs: Any) -> Any:
    import torch

    from star.learning.actor import Actor, Normaliser

    n = robot.dof
    norm = Normaliser(obs.mean(0), obs.std(0).clamp_min(1e-3))
    s = np.full(n, max_step)
    return Actor(norm, K, -s, s, init_log_std=0.0), torch


def train_relative(robot: Robot, cfg: RelativeConfig, log: Any = None) -> tuple[Layers, dict]:
    """Train a relative network; returns (layers on raw Eq. (2) obs, info).

    Each step: a batch of tasks (start q, target) from the configured regions;
    ``near_frac`` of them start near a configuration that reaches the target.
    The actor is applied ``unroll`` times, q <- clip(q + clip(dq, +-max_step)),
    and the loss is the mean distance |FK(q_t) - p_tar| over the unrolled steps.
    """
    import torch

    from star.learning.envs import observation

    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng([cfg.seed, 5150])
    lo, hi = robot.joint_limits
    lo_t = torch.tensor(np.array(lo), dtype=torch.float32)
    hi_t = torch.tensor(np.array(hi), dtype=torch.float32)

    bank_n = cfg.bank_size
    tar_bank, tar_q = _draw(robot, cfg, bank_n, cfg.target_partition, rng)
    start_bank = (
        None
        if cfg.start_partition is None
        else _draw(robot, cfg, bank_n, cfg.start_partition, rng)[1]
    )

    def batch(n: int) -> tuple[Any, Any]:
        j = rng.integers(0, bank_n, size=n)
        tar = tar_bank[j]
        if start_bank is None:
            q0 = robot.sample_q(n, rng)
        else:
            q0 = start_bank[rng.integers(0, bank_n, size=n)]
        near = rng.random(n) < cfg.near_frac
        q0[near] = np.clip(
            tar_q[j][near] + rng.normal(0, cfg.near_sigma, size=(int(near.sum()), robot.dof)),
            lo,
            hi,
        )
        return (torch.as_tensor(q0, dtype=torch.float32), torch.as_tensor(tar, dtype=torch.float32))

    def fk(q: Any) -> Any:
        return robot.fk(q.to(torch.float64)).to(torch.float32)

    q0, tar = batch(min(8192, 8 * cfg.batch_size))
    p0 = fk(q0)
    actor, _ = _relative_actor(robot, cfg.K, cfg.max_step, observation(q0, p0, tar))
    opt = torch.optim.Adam(actor.net.parameters(), lr=cfg.learning_rate)
    ev_q, ev_tar = batch(cfg.eval_tasks)
    t0 = time.monotonic()
    step = 0
    hist = []
    while step < cfg.steps and time.monotonic() - t0 < cfg.max_seconds:
        # Cosine decay over whichever limit (steps or wall seconds) is nearer.
        frac = min(1.0, max(step / cfg.steps, (time.monotonic() - t0) / cfg.max_seconds))
        for g in opt.param_groups:
            g["lr"] = cfg.lr_final + 0.5 * (cfg.learning_rate - cfg.lr_final) * (
                1 + math.cos(math.pi * frac)
            )
        q, tar = batch(cfg.batch_size)
        p = fk(q)
        loss = torch.zeros(())
        for _ in range(cfg.unroll):
            dq = actor(observation(q, p, tar))
            dq = torch.maximum(torch.minimum(dq, actor.half_range), -actor.half_range)
            q = torch.maximum(torch.minimum(q + dq, hi_t), lo_t)
            p = fk(q)
            loss = loss + (p - tar).norm(dim=-1).mean()
        opt.zero_grad()
        (loss / cfg.unroll).backward()
        opt.step()
        step += 1
        if step % 200 == 0 or step == cfg.steps:
            d = kinematic_rollout(
                robot,
                actor.export_layers(),
                cfg.max_step,
                ev_q.numpy(),
                ev_tar.numpy(),
                RELATIVE_STEPS,
            )
            rec = {
                "step": step,
                "seconds": round(time.monotonic() - t0, 1),
                "loss": float(loss.detach()) / cfg.unroll,
                "success_50": float(np.mean(d <= cfg.tau)),
                "median_mm": float(np.median(d) * 1000),
            }
            hist.append(rec)
            if log is not None:
                print(json.dumps(rec), file=log, flush=True)
    layers = actor.export_layers()
    d = kinematic_rollout(robot, layers, cfg.max_step, ev_q.numpy(), ev_tar.numpy(), RELATIVE_STEPS)
    info = {
        "steps": step,
        "seconds": time.monotonic() - t0,
        "kinematic_success_50_steps": float(np.mean(d <= cfg.tau)),
        "kinematic_median_distance_m": float(np.median(d)),
        "history": hist,
    }
    return layers, info


def relative_ppo_config(max_iterations: int, max_seconds: float) -> Any:
    """PPO for a relative mapping (the memory-rich network, Fig. 8's relative one):
    episodes of up to RELATIVE_STEPS joint changes, reward Eq. (4) per step with the
    adaptive alpha, a critic with GAE (the multi-step return needs one). Measured in
    docs/training.md; the one-shot options (steered std, task groups) do not apply."""
    from star.learning.ppo import AlphaAdapt, PPOConfig

    return PPOConfig(
        batch_size=2048 * 16,
        num_steps=16,
        gamma=0.95,
        gae_lambda=0.95,
        clip_coef=0.2,
        desired_kl=0.01,
        init_log_std=-1.0,
        critic_width=128,
        alpha=AlphaAdapt(3.0),
        keep_best=True,
        eval_targets=1024,
        max_iterations=max_iterations,
        max_seconds=max_seconds,
    )


def whole_space_check(
    robot: Robot, layers: Layers, max_step: float, n: int = 2048, seed: int = 777
) -> dict[str, float]:
    """Kinematic success (d <= 5 mm within RELATIVE_STEPS inferences) and median final
    distance (m) of a relative network on n tasks with starts uniform in the joint
    limits and targets uniform over the reachable set: one yardstick for every
    memory-rich network, however it was trained."""
    rng = np.random.default_rng(seed)
    q0 = robot.sample_q(n, rng)
    tar = robot.fk(robot.sample_q(n, rng))
    d = kinematic_rollout(robot, layers, max_step, q0, tar, RELATIVE_STEPS)
    return {
        "whole_space_success": float(np.mean(d <= 0.005)),
        "whole_space_median_distance_m": float(np.median(d)),
    }


def heuristic_check(
    robot: Robot, layers: Layers, max_step: float, P: int, n: int = 2048, seed: int = 777
) -> dict[str, float]:
    """whole_space_check's tasks run by the heuristic at P partitions (each step the
    current partition's turned network)."""
    rng = np.random.default_rng(seed)
    q0 = robot.sample_q(n, rng)
    tar = robot.fk(robot.sample_q(n, rng))
    d = kinematic_rollout(robot, layers, max_step, q0, tar, RELATIVE_STEPS, partitions=P)
    return {
        "heuristic_success": float(np.mean(d <= 0.005)),
        "heuristic_median_distance_m": float(np.median(d)),
    }


def _claim_run_dir(run_dir: str | None, ident: dict[str, Any]) -> None:
    """Record which run a --run-dir belongs to; refuse a folder that holds another one
    (its checkpoint would silently start this run from that run's weights)."""
    if run_dir is None:
        return
    from star.files import atomic_write_json

    f = Path(run_dir) / "run.json"
    if f.is_file():
        had = json.loads(f.read_text())
        if had != ident:
            raise ValueError(
                f"{run_dir} holds the run {had}, not {ident}, so it cannot be continued; "
                "use an empty run folder"
            )
        return
    f.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(f, ident)


@dataclass(frozen=True)
class WarmStart:
    """A stored relative network to start a *-ppo run from (--init-from), read on the
    driver: its layers, meta, file name and the file's sha256."""

    layers: Layers
    meta: dict[str, Any]
    file: str
    sha256: str


@dataclass(frozen=True)
class BaselineJob:
    """One baseline training run, whole (picklable: it travels to a Ray worker): the robot
    ref (and, for a user's arm, its file: star.learning.jobs.robot_file_of), the kind, the
    command's options and the warm start. train_baseline is a pure, seeded function of it."""

    robot: str
    kind: str
    args: dict[str, Any]
    warm: WarmStart | None = None
    robot_file: RobotFile | None = None


def train_baseline(job: BaselineJob, robot: Robot | None = None) -> tuple[Layers, dict[str, Any]]:
    """Run job (robot: the loaded arm where the caller has it, else loaded here from the
    job): (layers, meta without the driver's fields)."""
    import torch

    from star.kinematics.robots import load_robot
    from star.learning.jobs import arrived_robot

    torch.set_num_threads(job.args["threads"])
    if robot is None:
        robot = load_robot(arrived_robot(job.robot, job.robot_file))
    return _train_kind(robot, job.kind, argparse.Namespace(**job.args), sys.stderr, job.warm)


def _train_kind(
    robot: Robot, kind: str, args: argparse.Namespace, log: Any, warm: WarmStart | None = None
) -> tuple[Layers, dict[str, Any]]:
    if kind in ("memrich", "rel-p0of32"):
        common = {"steps": args.steps, "max_seconds": args.max_seconds, "seed": args.seed}
        if kind == "memrich":
            cfg = RelativeConfig(K=args.hidden or 128, **common)
        else:
            cfg = RelativeConfig(
                K=args.hidden or 64,
                P=32,
                start_partition=0,
                target_partition=0,
                near_frac=0.3,
                **common,
            )
        layers, info = train_relative(robot, cfg, log)
        return layers, {
            "mapping": "relative",
            "K": cfg.K,
            "max_step": cfg.max_step,
            "trainer": "star.paper.baselines.train_relative",
            "config": cfg.to_dict(),
            **info,
            **(whole_space_check(robot, layers, cfg.max_step) if kind == "memrich" else {}),
        }
    if kind in ("memrich-ppo", "rel-p0of32-ppo", "heuristic-ppo"):
        from star.learning.envs import ReachConfig, TargetBank, TorchReachEnv
        from star.learning.ppo import train_ppo

        cfg = relative_ppo_config(args.steps, args.max_seconds)
        if args.init_log_std is not None:
            cfg.init_log_std = args.init_log_std
        if args.learning_rate is not None:
            cfg.learning_rate = args.learning_rate
        cfg.critic_warmup = args.critic_warmup
        target_P = 1  # targets anywhere
        if kind == "memrich-ppo":  # the whole task space, starts anywhere
            K, starts = args.hidden or 128, None
        elif kind == "heuristic-ppo":  # starts in partition 0 of P, targets anywhere
            K = args.hidden or heuristic_width(robot, args.partitions)
            starts = TargetBank(robot, args.partitions, 0, 200_000, seed=args.seed + 1)
        else:  # Fig. 8: starts and targets in partition 0 of 32 (the conventional set-up)
            K, target_P = args.hidden or 64, 32
            starts = TargetBank(robot, target_P, 0, 200_000, seed=args.seed + 1)
        env = TorchReachEnv(
            robot,
            target_P,
            0,
            cfg.num_envs,
            ReachConfig(episode_steps=RELATIVE_STEPS),
            seed=args.seed,
            mapping="relative",
            max_step=RELATIVE_MAX_STEP,
            starts=starts,
        )
        init, init_meta = _warm_start(robot, warm)
        ident = {"robot": robot.name, "kind": kind, "K": K, "seed": args.seed}
        if kind == "heuristic-ppo":
            ident["partitions"] = args.partitions
        if init_meta:
            ident["init_from"] = init_meta["sha256"]
        _claim_run_dir(args.run_dir, ident)
        res = train_ppo(
            env, K, cfg, seed=args.seed, run_dir=args.run_dir, progress=True, init_actor=init
        )
        if kind == "memrich-ppo":
            check = whole_space_check(robot, res.layers, RELATIVE_MAX_STEP)
        elif kind == "heuristic-ppo":
            check = heuristic_check(robot, res.layers, RELATIVE_MAX_STEP, args.partitions)
        else:
            check = {}
        extra = {"partitions": args.partitions} if kind == "heuristic-ppo" else {}
        return res.layers, {
            "mapping": "relative",
            "K": K,
            "max_step": RELATIVE_MAX_STEP,
            "trainer": "star.learning.ppo.train_ppo",
            "config": cfg.to_dict(),
            "episode_steps": RELATIVE_STEPS,
            "iterations": res.iterations,
            "seconds": res.seconds,
            "held_out_success": res.success,
            "held_out_median_distance_m": res.median_distance,
            **extra,
            **({"init_from": init_meta} if init_meta else {}),
            **check,
        }
    if kind == "abs-p0of32":
        from star.learning.envs import TorchReachEnv
        from star.learning.fk_trainer import FKConfig, train_fk

        K = args.hidden or 64
        env = TorchReachEnv(robot, 32, 0, num_envs=1, seed=args.seed, bank_size=50_000)
        fk_cfg = FKConfig(
            max_steps=args.steps, max_seconds=args.max_seconds, unroll=2, batch_size=2048
        )
        fk_res = train_fk(env, K, fk_cfg, seed=args.seed, progress=False)
        return fk_res.layers, {
            "mapping": "absolute",
            "K": K,
            "max_step": None,
            "trainer": "star.learning.fk_trainer.train_fk",
            "config": fk_cfg.to_dict(),
            "steps": fk_res.steps,
            "seconds": fk_res.seconds,
            "kinematic_one_shot_success": fk_res.success,
            "kinematic_median_distance_m": fk_res.median_distance,
        }
    raise ValueError(f"unknown kind {kind!r}; known: {KINDS}")


def _load_warm(robot: Robot, path: str | None) -> WarmStart | None:
    """The --init-from network, read and checked on the driver (None without one)."""
    if path is None:
        return None
    import hashlib

    layers, meta = load_network(path)
    if meta.get("mapping") != "relative" or meta.get("robot") != robot.name:
        raise ValueError(
            f"--init-from {path} is a {meta.get('mapping')} network of {meta.get('robot')}, "
            f"not a relative network of {robot.name}"
        )
    file = Path(path) if Path(path).suffix == ".npz" else Path(path).with_suffix(".npz")
    return WarmStart(layers, meta, file.name, hashlib.sha256(file.read_bytes()).hexdigest())


def _warm_start(robot: Robot, warm: WarmStart | None) -> tuple[Any, dict[str, Any]]:
    """(init_actor for train_ppo, what to record) from a stored relative network, widened
    (star.learning.transfer.widen_layers) when the new network is wider; (None, {}) without one."""
    if warm is None:
        return None, {}
    from star.learning.transfer import widen_layers

    layers, meta = warm.layers, warm.meta

    def init(actor: Any) -> None:
        actor.import_layers(widen_layers(layers, actor.export_layers()))

    return init, {
        "file": warm.file,
        "sha256": warm.sha256,
        "K": int(meta["K"]),
        "kind": meta.get("kind"),
        "start_check": (
            whole_space_check(robot, layers, float(meta["max_step"]))
            if meta.get("partitions") is None
            else heuristic_check(robot, layers, float(meta["max_step"]), int(meta["partitions"]))
        ),
    }


def build_parser() -> argparse.ArgumentParser:
    """The options of `python -m star.paper.baselines`."""
    ap = argparse.ArgumentParser(
        prog="python -m star.paper.baselines",
        description="train a baseline network (see module docstring)",
    )
    ap.add_argument("--robot", required=True)
    ap.add_argument("--kind", required=True, choices=KINDS)
    ap.add_argument("--out", default=str(Path("models") / "baselines"))
    ap.add_argument("--hidden", type=int, default=None)
    ap.add_argument(
        "--steps", type=int, default=3000, help="gradient steps (*-ppo kinds: PPO iterations)"
    )
    ap.add_argument("--max-seconds", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--run-dir",
        default=None,
        help="*-ppo kinds: folder for the PPO log and checkpoint; a run stopped there continues "
        "(a folder holding another run is refused); with --backend ray, on the machine that "
        "runs the training",
    )
    ap.add_argument(
        "--partitions",
        type=int,
        default=None,
        help="heuristic-ppo: P; the network is partition 0's (starts there, targets anywhere)",
    )
    ap.add_argument(
        "--init-from",
        default=None,
        help="*-ppo kinds: a stored relative network (.npz) to start from, widened to --hidden "
        "when narrower (function-preserving: the start computes exactly what it did)",
    )
    ap.add_argument(
        "--init-log-std",
        type=float,
        default=None,
        help="*-ppo kinds: the exploration log-std to start from (normalised action units; "
        "default -1; a warm start wants its source's final one, e.g. -2.6)",
    )
    ap.add_argument(
        "--learning-rate",
        type=float,
        default=None,
        help="*-ppo kinds: the initial learning rate (default 3e-4; adapted to the KL after)",
    )
    ap.add_argument(
        "--critic-warmup",
        type=int,
        default=0,
        help="*-ppo kinds: first iterations that train only the critic (for a warm start)",
    )
    ap.add_argument(
        "--backend",
        choices=("process", "ray"),
        default="process",
        help="where the training runs: this process, or a Ray task of --threads CPUs on the "
        "cluster at --address (a local instance without one); the network file is written "
        "here either way (docs/training.md, 'Training on a cluster (Ray)')",
    )
    ap.add_argument("--address", default=None, help="--backend ray: the cluster's HEAD:PORT")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if (args.kind == "heuristic-ppo") != (args.partitions is not None):
        ap.error("--partitions goes with --kind heuristic-ppo, and that kind needs it")
    if args.partitions is not None and not 1 <= args.partitions <= 4096:
        ap.error(f"--partitions must be in [1, 4096], got {args.partitions}")
    if args.init_from is not None and not args.kind.endswith("-ppo"):
        ap.error("--init-from goes with the *-ppo kinds")
    import torch

    from star.kinematics.robots import load_robot

    torch.set_num_threads(args.threads)
    t0 = time.time()
    try:
        if args.address is not None and args.backend != "ray":
            raise ValueError("--address is for --backend ray")
        robot = load_robot(args.robot)
        job = BaselineJob(args.robot, args.kind, _job_args(args), _load_warm(robot, args.init_from))
        if args.backend == "ray":
            layers, meta = _on_ray(job, args)
        else:
            layers, meta = train_baseline(job, robot)
    except ValueError as exc:  # an unknown robot, a --run-dir holding another run
        print(f"python -m star.paper.baselines: error: {exc}", file=sys.stderr)
        return 2
    meta.update(
        {
            "robot": robot.name,
            "kind": args.kind,
            "model_sha256": robot.model_sha256,
            "command": recorded_command("python -m star.paper.baselines", argv),
            "created_unix": t0,
            "torch_threads": args.threads,
        }
    )
    name = args.kind if args.partitions is None else f"heuristic-P{args.partitions}"
    out = Path(args.out) / f"{robot.name}-{name}"
    save_network(out, layers, meta)
    print(json.dumps({k: v for k, v in meta.items() if k != "history"}, indent=1))
    return 0


def _job_args(args: argparse.Namespace) -> dict[str, Any]:
    """The options the training reads (not where it runs)."""
    return {k: v for k, v in vars(args).items() if k not in ("backend", "address", "out")}


def _on_ray(job: BaselineJob, args: argparse.Namespace) -> tuple[Layers, dict[str, Any]]:
    """train_baseline(job) as one Ray task of --threads CPUs (star.learning.ray_backend):
    the arm file's bytes travel with it, the layers and meta come back. A task that
    fails for good raises ValueError, saying why."""
    import os

    from star.learning.jobs import robot_file_of
    from star.learning.ray_backend import RayTasks, TaskFailed

    local_cpus = None if args.address else max(os.cpu_count() or 1, args.threads)
    tasks = RayTasks(train_baseline, args.address, local_cpus, cpus=args.threads)
    try:
        tasks.submit(job.kind, replace(job, robot_file=robot_file_of(job.robot)))
        return tasks.wait()[1]
    except TaskFailed as exc:
        raise ValueError(f"the training task {exc}") from None
    finally:
        tasks.close()
