"""`star train`: size the actor to a memory budget, search P, train a weight pool.

star train --robot panda --budget 32KiB --precision fp32 (--partitions P | --search)
           [--rho 0.98] [--workers N] [--batch N] [--backend process|ray [--address HOST:PORT]]
           [--trainer ppo|fk|fk+ppo] [--seed S]
           [--preset star|paper] [--set ppo.KEY=VALUE ...] --out DIR

The reach task and PPO come from a preset (star.learning.presets); `--set` changes
one setting of it by the key pool.json records it under (star.learning.config_flags).
The former one-value PPO flags (--lr, --group-size, ...) still work, hidden from --help,
so that the commands recorded in pool.json files and in the docs run as they did.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
from typing import TYPE_CHECKING, Any

from star.cli.common import HelpFormatter, add_robot_args, check_ranges, robot_from_args

if TYPE_CHECKING:
    from star.learning.envs import ReachConfig
    from star.learning.ppo import PPOConfig

# Far beyond any useful split (the paper's largest is 512) and small enough that a
# pool's bookkeeping stays in memory.
MAX_PARTITIONS = 1 << 16


def register(sub: argparse._SubParsersAction) -> None:
    _add_train(sub)


def _add_transfer_flags(p: argparse.ArgumentParser) -> None:
    """star train's flags of pool training by transfer and of the arm families."""
    x = p.add_argument_group(
        "transfer between partitions (sectors are turns of each other about joint 1)"
    )
    x.add_argument(
        "--transfer",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="train seed partitions in full, start every other one from its trained "
        "neighbours' turned actors and fine-tune it by PPO only while it is below --rho "
        "(default: the preset's, on for star; --no-transfer trains every partition from "
        "scratch)",
    )
    x.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        metavar="I",
        help="seed partitions trained in full (default: where the arm has sectors straight "
        "behind its base, the front sector and the middle one of those; else 0, plus the "
        "sector where partition 0's turned actor scores worst if it is below --rho)",
    )
    x.add_argument(
        "--seed-trainer",
        choices=["ppo", "fk", "fk+ppo"],
        default=None,
        help="trainer of the seed partitions (default: the preset's where --trainer is "
        "ppo, fk+ppo for star; else --trainer); fk+ppo warms PPO up with --fk-steps of "
        "the FK trainer, which gets PPO's success in about 0.6 of its time",
    )
    x.add_argument(
        "--fine-tune-seconds",
        type=float,
        default=30.0,  # TransferSpec.fine_tune_seconds (tests/test_cli.py pins them)
        help="at most this long fine-tuning a transferred partition (0 = none), and the "
        "PPO phase of a sector trained in its arm family's window (default: %(default)s)",
    )
    x.add_argument(
        "--family-fk-steps",
        type=int,
        default=8_000,  # TransferSpec.family_fk_steps
        help="a sector behind the base that joint 1 cannot point at trains from scratch "
        "in one arm family's joint-1 window: this many FK steps, then PPO for at most "
        "--fine-tune-seconds (0 = turn and fine-tune it like any other; default: "
        "%(default)s)",
    )
    x.add_argument(
        "--arm-families",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="(default: the preset's, on for star) train a sector behind the base in one "
        "arm family's joint-1 window; --no-arm-families: over joint 1's whole range (mixes "
        "the arm's "
        "two ways of reaching them; about 0.85 there against 0.96 with a window)",
    )


# star train's former PPO flags, each now `--set KEY=VALUE`: kept, hidden from --help, so
# that the commands recorded in pool.json files and the docs still run
_FORMER_PPO_FLAGS = {
    "--lr": "ppo.learning_rate",
    "--batch-size": "ppo.batch_size",
    "--num-steps": "ppo.num_steps",
    "--target-kl": "ppo.desired_kl",
    "--init-log-std": "ppo.init_log_std",
    "--alpha-adapt": "ppo.alpha_adapt",
    "--alpha-stat": "ppo.alpha_stat",
    "--std-joint-ratio": "ppo.std_joint_ratio",
    "--bound-coef": "ppo.bound_coef",
    "--hard-task-share": "ppo.hard_task_share",
    "--hard-task-power": "ppo.hard_task_power",
    "--group-size": "ppo.group_size",
    "--actor-inputs": "ppo.actor_inputs",
    "--ema-decay": "ppo.ema_decay",
    "--keep-best": "ppo.keep_best",
}
# record keys star train sets from flags of its own (--max-seconds, ...), and --tau
_OWN_FLAGS = ("ppo.max_iterations", "ppo.max_seconds", "ppo.stop_success", "reach.tau")


def _add_recipe_flags(p: argparse.ArgumentParser) -> None:
    """--preset, --set KEY=VALUE and the former reach and PPO flags (hidden)."""
    from star.learning.config_flags import add_settings, field_kinds, former_flags
    from star.learning.envs import ReachConfig
    from star.learning.ppo import record_types
    from star.learning.presets import DEFAULT_PRESET, PRESETS

    r = p.add_argument_group("how to train (the reach task and PPO; docs/training.md)")
    r.add_argument(
        "--preset",
        choices=list(PRESETS),
        default=DEFAULT_PRESET,
        help="; ".join(f"{name}: {preset.summary}" for name, preset in PRESETS.items()),
    )
    kinds = {f"ppo.{k}": t for k, t in record_types().items()}
    kinds.update(field_kinds(ReachConfig, "reach"))
    kinds = {k: t for k, t in kinds.items() if k not in _OWN_FLAGS}
    add_settings(r, kinds, {**former_flags(ReachConfig, "reach"), **_FORMER_PPO_FLAGS})


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="size the actor to a memory budget, search P, train a weight pool (Algorithm 1)",
        description="Algorithm 1 + 2. The actor (the only deployed network) is sized to the "
        "budget; the critic is not counted. Budgets: KiB/MiB = 1024-based, KB/MB = 1000-based.",
        formatter_class=HelpFormatter,
    )
    add_robot_args(p)
    p.add_argument("--budget", required=True, help="actor memory budget, e.g. 32KiB, 16KB, 4096")
    p.add_argument(
        "--precision", default="fp32", choices=["fp32", "int16"], help="actor arithmetic"
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--partitions", type=int, help="number of azimuth partitions P (no search)")
    g.add_argument("--search", action="store_true", help="search the smallest P reaching rho")
    p.add_argument("--rho", type=float, default=0.98, help="success rate to accept P")
    p.add_argument("--tau", type=float, default=0.005, help="success distance, metres")
    p.add_argument("--workers", type=int, default=1, help="parallel partition trainers")
    p.add_argument(
        "--batch",
        type=int,
        default=1,
        help="up to N actors per worker at once, their PPO runs trained as one batched "
        "program (about 2x the samples per second at 16; the 'star' preset only)",
    )
    p.add_argument(
        "--backend",
        choices=("process", "ray"),
        default="process",
        help="where the jobs run: this machine's processes (--workers), or Ray tasks "
        '(pip install ".[ray]"; a local instance of --workers CPUs, else the machine\'s)',
    )
    p.add_argument(
        "--address",
        help="with --backend ray: a running Ray cluster's head, HOST:PORT (ray start --head)",
    )
    p.add_argument(
        "--trainer",
        default="ppo",
        choices=["ppo", "fk", "fk+ppo"],
        help="PPO (the paper's), gradient descent through the FK, or FK then PPO",
    )
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--out", required=True, help="output folder (the weight pool); resumable")
    p.add_argument(
        "--hidden",
        type=int,
        default=None,
        help="hidden width K (default: the largest that fits the budget)",
    )
    p.add_argument("--search-start", type=int, default=1, help="first P the search tries")
    p.add_argument("--max-partitions", type=int, default=4096, help="largest P the search tries")
    p.add_argument(
        "--bounds",
        action="append",
        default=[],
        help="search.json (or its folder) from other budgets to bound the search",
    )
    p.add_argument(
        "--eval-targets",
        type=int,
        default=1000,
        help="held-out MuJoCo tasks measuring each partition's success",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (single worker)")
    p.add_argument(
        "--only",
        type=int,
        nargs="+",
        default=None,
        metavar="I",
        help="train only these partitions (the pool stays incomplete)",
    )
    p.add_argument(
        "--retrain",
        nargs="+",
        default=None,
        metavar="I",
        help="train these stored partitions again, or 'families' for every sector behind "
        "the base that joint 1 cannot point at; a new actor replaces the stored one only "
        "if it scores higher in physics (pool.json keeps both records)",
    )
    p.add_argument(
        "--bank-size", type=int, default=200_000, help="training targets drawn per partition"
    )
    _add_transfer_flags(p)
    t = p.add_argument_group("training length (per partition; first limit reached stops)")
    t.add_argument("--max-seconds", type=float, default=600.0, help="wall seconds")
    t.add_argument("--max-iterations", type=int, default=100_000, help="PPO iterations")
    t.add_argument("--fk-steps", type=int, default=20_000, help="FK-trainer steps")
    t.add_argument(
        "--fk-batch",
        type=int,
        default=1_024,  # FKConfig.batch_size (tests/test_cli.py pins them)
        help="tasks per FK-trainer step (default: %(default)s; 4,096 until 2026-12-18, "
        "whose steps take twice as long for the same success)",
    )
    t.add_argument(
        "--stop-success",
        type=float,
        default=None,
        help="stop when the kinematic held-out one-shot success reaches this "
        "(default: rho + 0.01, capped at 0.999: 2 misses in PPO's 2,048 held-out tasks)",
    )
    _add_recipe_flags(p)
    p.set_defaults(func=cmd_train)


def build_spec(args: argparse.Namespace, robot_dof: int) -> tuple:
    from star.hardware.sizing import max_hidden_width, parse_budget
    from star.learning.fk_trainer import FKConfig
    from star.learning.spec import TrainSpec

    budget = parse_budget(args.budget)
    K = args.hidden or max_hidden_width(budget, robot_dof, args.precision)
    if K > MAX_HIDDEN:
        raise ValueError(
            f"--budget {args.budget}: sizes the actor to K = {K} hidden units, beyond the "
            f"{_TRAIN_RANGES['hidden'][1]} this trainer supports; give a smaller budget"
        )
    reach, ppo = _recipe(args)
    # capped at 0.999: 2 misses in the 2,048 held-out tasks; training on for 1.0 would
    # only spend the rest of --max-seconds (the DRV90L back seed stopped at 527 of 710 s)
    stop = args.stop_success if args.stop_success is not None else min(0.999, args.rho + 0.01)
    ppo.max_seconds = args.max_seconds
    ppo.max_iterations = args.max_iterations
    ppo.stop_success = stop
    if args.trainer != "fk":  # refuse before a pool folder is made
        from star.learning.envs import check_task_settings

        check_task_settings(episode_steps=reach.episode_steps)  # before what depends on it
        ppo.check(episode_steps=reach.episode_steps)
    fk = FKConfig(
        max_steps=args.fk_steps,
        batch_size=args.fk_batch,
        max_seconds=args.max_seconds,
        stop_success=stop,
    )
    spec = TrainSpec(
        robot=args.robot,
        K=K,
        trainer=args.trainer,
        seed=args.seed,
        reach=reach,
        ppo=ppo,
        fk=fk,
        eval_targets=args.eval_targets,
        threads=args.threads,
        bank_size=args.bank_size,
        arm_families=args.arm_families,
    )
    return spec, budget


def _recipe(args: argparse.Namespace) -> tuple[ReachConfig, PPOConfig]:
    """The preset's reach task and PPO config with the --set (and former flag) values."""
    from star.learning.config_flags import settings_of
    from star.learning.presets import PRESETS

    preset = PRESETS[args.preset]
    settings = settings_of(args)
    reach = dataclasses.replace(preset.reach(args.tau), **settings.get("reach", {}))
    return reach, preset.ppo().updated(settings.get("ppo", {}))


def _preset_defaults(args: argparse.Namespace) -> None:
    """--transfer, --arm-families and (for a PPO pool) --seed-trainer not given: the
    preset's."""
    from star.learning.presets import PRESETS

    preset = PRESETS[args.preset]
    if args.transfer is None:
        args.transfer = preset.transfer
    if args.arm_families is None:
        args.arm_families = preset.arm_families
    if args.seed_trainer is None and args.trainer == "ppo":
        args.seed_trainer = preset.seed_trainer


def _retrain_arg(values: list[str] | None) -> list[int] | str | None:
    if values is None:
        return None
    if values == ["families"]:
        return "families"
    try:
        return [int(v) for v in values]
    except ValueError:
        raise ValueError(
            f"--retrain takes partition numbers or the word 'families', got {' '.join(values)}"
        ) from None


MAX_HIDDEN = 1 << 16  # units per hidden layer a training run accepts

# flag: (lowest, highest, lowest allowed itself?); None means unbounded on that side
_TRAIN_RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "partitions": (1, MAX_PARTITIONS, True),
    "rho": (0.0, 1.0, False),
    "tau": (0.0, None, False),
    "workers": (1, 256, True),
    "batch": (1, 4096, True),
    "threads": (1, 1024, True),
    "hidden": (1, MAX_HIDDEN, True),
    "eval_targets": (1, None, True),
    "bank_size": (1, None, True),
    "max_seconds": (0.0, None, False),
    "max_iterations": (1, None, True),
    "fk_steps": (1, None, True),
    "fk_batch": (1, None, True),
    "fine_tune_seconds": (0.0, None, True),
    "family_fk_steps": (0, None, True),
    "search_start": (1, MAX_PARTITIONS, True),
    "max_partitions": (1, MAX_PARTITIONS, True),
}


def standing(pool: Any, rho: float, command: str) -> list[str]:
    """The pool against rho, for the end of `star train`: how many actors are below it
    (each named, worst first), and what to try next."""
    P, keys = pool.P, pool.finished_keys()
    rates = {k: pool.info(k).get("success_rate") for k in keys}
    known = {k: float(r) for k, r in rates.items() if r is not None}
    if not known:
        return []

    def name(k: int) -> str:
        return str(k) if k < P else f"{k} (inner, sector {k - P})"

    below = sorted((r, k) for k, r in known.items() if r < rho)
    mean = sum(known.values()) / len(known)
    done = len(pool.finished())
    head = (
        f"star train: {pool.path}: {done} of {P} partitions trained; partition success "
        f"(physics, each on its own sector) mean {mean:.4f}, min {min(known.values()):.4f}"
    )
    if not below:
        return [
            f"{head}; every actor reaches rho {rho:g}.",
            f"  next: the whole task space, as deployed: star eval --pool {pool.path} "
            "--targets 5000 [--precision int16] --record",
        ]
    shown = ", ".join(f"{name(k)}: {r:.3f}" for r, k in below[:12])
    more = f", and {len(below) - 12} more" if len(below) > 12 else ""
    redo = " ".join(str(k) for k in sorted(k for _, k in below))
    longer_args = _longer(pool.meta)
    longer = tuple(a for a in longer_args if a.startswith("--"))
    return [
        f"{head}. WARNING: {len(below)} of {len(known)} actors are below rho {rho:g}: "
        f"{shown}{more}.",
        "  next: train those again for longer (a retrained actor replaces the stored one only "
        "if it scores higher):",
        f"    {_without(command, ('--retrain', *longer))} --retrain {redo} {' '.join(longer_args)}",
        "  or give each actor more room (a larger --budget) or less space (more --partitions); "
        f"then measure: star eval --pool {pool.path} --targets 5000",
    ]


def _longer(meta: dict[str, Any]) -> list[str]:
    """Options that give a retrain more time than the pool's own run had: twice the FK
    steps for the FK trainer, twice the PPO seconds and fine-tunes of at least 300 s."""
    cfg = meta.get("train_config", {})
    out = []
    if str(meta.get("trainer", "")).startswith("fk"):
        out += ["--fk-steps", str(2 * int(cfg.get("fk", {}).get("max_steps", 20_000)))]
    if "ppo" in str(meta.get("trainer", "")) or meta.get("transfer"):
        ppo_s = float(cfg.get("ppo", {}).get("max_seconds", 600.0))
        out += ["--max-seconds", f"{2 * ppo_s:g}"]
    if meta.get("transfer"):
        ft = float(meta["transfer"].get("fine_tune_seconds", 120.0))
        out += ["--fine-tune-seconds", f"{max(300.0, 2 * ft):g}"]
    return out


def _without(command: str, flags: tuple[str, ...]) -> str:
    """The command with `flags` and the values after them taken out."""
    words, out, skip = command.split(), [], False
    for w in words:
        if w in flags:
            skip = True
            continue
        if skip and not w.startswith("--"):
            continue
        skip = False
        out.append(w)
    return " ".join(out)


#: the --address forms Ray joins: HOST:PORT, ray://HOST:PORT (Ray Client), auto
_RAY_ADDRESS = re.compile(
    r"auto|(?:ray://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(?P<port>[0-9]{1,5})"
)


def cmd_train(args: argparse.Namespace) -> int:
    import torch

    check_ranges(args, _TRAIN_RANGES)
    _preset_defaults(args)
    from star.files import check_output_dir, probe_writable

    check_output_dir(args.out, "--out")
    probe_writable(args.out)  # a read-only or unwritable --out, before any training
    if args.backend == "ray":  # no Ray, or no address Ray could join: before --out is made
        from star.learning.ray_backend import import_ray

        import_ray()
        m = None if args.address is None else _RAY_ADDRESS.fullmatch(args.address)
        if args.address is not None and not (m and 0 < int(m["port"] or 1) < 65536):
            raise ValueError(
                f"--address {args.address!r}: give the Ray head's HOST:PORT (what ray start "
                "--head prints, e.g. 10.0.0.5:6379), ray://HOST:PORT or auto"
            )
    for i in args.seeds or []:
        if args.partitions is not None and not 0 <= i < args.partitions:
            raise ValueError(f"--seeds {i}: must be a partition in [0, {args.partitions})")

    from star.hardware.sizing import actor_bytes
    from star.learning.pool_run import train_pool
    from star.learning.spec import TransferSpec

    torch.set_num_threads(args.threads)
    robot = robot_from_args(args)
    args.robot = robot.ref  # the spec, the pool and the workers name the robot by its ref
    spec, budget = build_spec(args, robot.dof)
    used = actor_bytes(robot.dof, spec.K, args.precision)
    if used > budget:
        raise ValueError(f"--hidden {spec.K} needs {used} bytes, over the budget {budget}")
    print(
        f"star train: {robot.name}, budget {budget} bytes at {args.precision}: K = {spec.K} "
        f"(actor {used} bytes; only the actor is deployed and counted)",
        file=sys.stderr,
    )
    from concurrent.futures.process import BrokenProcessPool

    from star.kinematics.task_space import _joint1_is_base_yaw
    from star.learning.runner import JobsFailed

    if args.transfer and _joint1_is_base_yaw(robot) == 0.0:
        print(
            f"star train: {robot.name}'s first joint ({robot.joint_names[0]}) is not a yaw "
            "about the vertical axis through the base, so sectors are not turns of each "
            "other: each partition trains from its own start (no transfer)",
            file=sys.stderr,
        )
        args.transfer = False
    try:
        pool = train_pool(
            spec,
            budget,
            args.precision,
            args.out,
            P=args.partitions,
            rho=args.rho,
            workers=args.workers,
            start_P=args.search_start,
            max_P=args.max_partitions,
            bounds_files=args.bounds,
            only=args.only,
            retrain=_retrain_arg(args.retrain),
            transfer=TransferSpec(
                args.seeds, args.fine_tune_seconds, args.seed_trainer, args.family_fk_steps
            )
            if args.transfer
            else None,
            command=args.recorded_command,  # star.cli.main's, computed once
            backend=args.backend,
            address=args.address,
            batch=args.batch,
        )
    except JobsFailed as exc:
        print(
            f"star: error: {len(exc.failed)} job(s) failed; every other finished actor is "
            f"stored in {args.out}:\n{exc}\nRun the same command again to train them.",
            file=sys.stderr,
        )
        return 1
    except BrokenProcessPool:
        print(
            "star: error: a worker process died (killed, or out of memory) while training; "
            f"the partitions already in {args.out} are kept: run the same command again to "
            "continue",
            file=sys.stderr,
        )
        return 1
    rates = [pool.info(i)["success_rate"] for i in pool.finished()]
    for line in standing(pool, args.rho, args.recorded_command):
        print(line, file=sys.stderr)
    print(
        json.dumps(
            {
                "pool": str(pool.path),
                "P": pool.P,
                "K": pool.K,
                "partitions_done": len(rates),
                "min_success": min(rates) if rates else None,
                "mean_success": sum(rates) / len(rates) if rates else None,
                "wall_seconds_this_run": round(pool.meta["train_wall_seconds_this_run"], 1),
                "wall_seconds_total": round(pool.meta["train_wall_seconds_total"], 1),
            }
        )
    )
    return 0
