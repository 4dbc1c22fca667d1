"""The jobs of a training run: one actor each, a pure, seeded function of its Job record.

A Job carries everything its actor depends on (the TrainSpec with the robot's ref, the
configurations and the seed; the actor's key; the actors it starts from), so it can run
in this process, in a worker process or on another machine (star.learning.runner), and a
job rerun after a fault gives the same actor. `run_job(job)` returns a JobResult: the
actor's layers and its measurements, which the driver stores (star.learning.store).

- train_partition: a sector's actor (or its inner actor) trained from scratch by
  spec.trainer, then measured in MuJoCo physics (star.learning.physics).
- transfer_partition: a sector's actor turned from trained neighbours
  (star.learning.transfer), fine-tuned by PPO only where physics puts it below rho.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

import star
from star.kinematics.robots import (
    ROBOT_NAMES,
    ROBOT_VARIANTS,
    Robot,
    load_robot,
    parse_ref,
    robot_ref,
)
from star.layers import Layers
from star.learning.actor import Actor, held_out_tasks, one_shot_checks
from star.learning.arm_family import InnerBand, Joint1Window, inner_band, joint1_window
from star.learning.envs import TorchReachEnv
from star.learning.fk_trainer import train_fk
from star.learning.keys import ActorKey
from star.learning.physics import evaluate_actor
from star.learning.spec import TrainSpec
from star.learning.steps import Clock, PPORun, Steps, drive, run_together
from star.learning.transfer import joint_shifts, turn_actor
from star.pool import layers_to_torch

# Initial log-std (normalised action units) of a fine-tuned warm start: about where the
# steered std of a converged seed partition ends (e^-5.5 = 0.004 of the half range), so
# that the first updates do not explore far from an actor that already works.
WARM_LOG_STD = -5.5

JobKind = Literal["train", "transfer", "batch"]


class StarVersionError(RuntimeError):
    """A worker runs another star than the driver that made the job (its results would
    not be the driver's)."""


class JobFailed(RuntimeError):
    """One job failed for good (a backend's retries spent, or its own code raised); a
    backend raises it from wait() (star.learning.runner)."""

    def __init__(self, key: ActorKey, why: str) -> None:
        super().__init__(f"{key}: {why}")
        self.key, self.why = key, why


@dataclass(frozen=True)
class RobotFile:
    """A user's arm file (MJCF or URDF) carried in a Job, for a worker that cannot read
    the driver's files: its name, its bytes and their sha256 (checked on arrival)."""

    name: str
    data: bytes
    sha256: str


@dataclass(frozen=True)
class Job:
    """One actor to make; `run_job` is a pure function of these fields (picklable).

    kind "train": trained from scratch by spec.trainer. kind "transfer": turned from
    `sources` (partition -> its stored layers: the wave neighbours and the seeds, which
    the driver fills in once `after` is stored) and fine-tuned below rho for at most
    fine_tune_seconds (s). kind "batch": the jobs of `batch`, run in one process with
    their PPO runs batched (star.learning.steps.run_together); its key is the first's."""

    key: ActorKey
    P: int  # partitions (azimuth sectors) of the pool
    spec: TrainSpec  # robot ref, configurations, seed
    kind: JobKind = "train"
    after: tuple[ActorKey, ...] = ()  # stored before this job starts
    run_dir: str | None = None  # checkpoints, on the machine that runs the job
    rho: float = 0.0  # transfer: the success (share of tasks) a fine-tune stops at
    fine_tune_seconds: float = 0.0  # transfer: at most this long a fine-tune (s)
    sources: Mapping[int, Layers] = field(default_factory=dict)
    # set by `portable` for a worker on another machine: the robot's file, when it is
    # one, and the driver's star_version() (a worker with another one refuses the job)
    robot_file: RobotFile | None = None
    star_version: str | None = None
    batch: tuple[Job, ...] = ()


def star_version() -> str:
    """This process's star: its version and a hash of its Python sources (two checkouts
    of one version with other code differ), or $STAR_VERSION where set (on every machine
    alike: to vouch for checkouts that differ in files that do not change results, say
    a tree being edited while it trains)."""
    return os.environ.get("STAR_VERSION") or f"{star.__version__}+{_source_hash()[:12]}"


@functools.cache
def _source_hash() -> str:
    root = Path(star.__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def portable(job: Job) -> Job:
    """job as it travels to a machine that shares no files with the driver: with the
    robot's file (a user's arm; the shipped arms come with the package) and the driver's
    star_version(). The spec (configurations, seed) and the sources already travel."""
    batch = tuple(portable(j) for j in job.batch)
    return replace(job, robot_file=robot_file_of(job.spec.robot), star_version=star_version(),
                   batch=batch)  # fmt: skip


def batch_of(jobs: Sequence[Job]) -> Job:
    """One job that runs `jobs` in one process, their PPO runs batched."""
    first = jobs[0]
    return Job(first.key, first.P, first.spec, kind="batch", batch=tuple(jobs))


def one_thread(job: Job) -> Job:
    """job (and a batch's every job) with one torch thread, as a worker process runs it."""
    batch = tuple(one_thread(j) for j in job.batch)
    return replace(job, spec=replace(job.spec, threads=1), batch=batch)


def trains_ppo_batched(job: Job) -> bool:
    """Whether job trains an actor from scratch by PPO in a configuration that trains
    batched (star.learning.ppo.batched: one-shot task groups): the jobs worth a batch. A
    transfer job is not: most only turn and measure, and a batch's results land together."""
    ppo, reach = job.spec.ppo, job.spec.reach
    one_shot = ppo.groups is not None and reach.episode_steps == 1
    return job.kind == "train" and job.spec.trainer in ("ppo", "fk+ppo") and one_shot


def keys_of(job: Job) -> list[ActorKey]:
    """The actors a job makes: its own, or a batch's jobs'."""
    return [j.key for j in job.batch] if job.kind == "batch" else [job.key]


def robot_file_of(ref: str) -> RobotFile | None:
    """The file a robot ref names, to carry to another machine; None for a shipped arm."""
    source = parse_ref(ref)[0]
    if source in ROBOT_NAMES or source in ROBOT_VARIANTS:
        return None
    data = Path(source).read_bytes()
    return RobotFile(Path(source).name, data, hashlib.sha256(data).hexdigest())


def check_star_version(driver: str | None) -> None:
    """On a worker: refuse (StarVersionError) a task whose driver runs another star."""
    if driver is not None and driver != star_version():
        raise StarVersionError(
            f"this worker runs star {star_version()}, the driver star {driver}: "
            "install the same star on every machine of the cluster"
        )


def arrived_robot(ref: str, rf: RobotFile | None) -> str:
    """On a worker: ref pointed at the carried robot file (written to a temporary folder,
    its sha256 checked); ref itself without one."""
    if rf is None:
        return ref
    if hashlib.sha256(rf.data).hexdigest() != rf.sha256:
        raise ValueError(f"robot file {rf.name}: its bytes do not match their sha256")
    folder = Path(tempfile.gettempdir()) / "star-robots" / rf.sha256[:16]
    path = folder / rf.name
    if not path.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{rf.name}.{os.getpid()}"
        tmp.write_bytes(rf.data)
        os.replace(tmp, path)
    return robot_ref(str(path), *parse_ref(ref)[1:])


def _arrived(job: Job) -> Job:
    """A portable job on the machine that runs it: refused if this star is another than
    the driver's; its robot file written to a temporary folder and the spec pointed at it."""
    check_star_version(job.star_version)
    if job.robot_file is None:
        return job
    ref = arrived_robot(job.spec.robot, job.robot_file)
    return replace(job, spec=replace(job.spec, robot=ref), robot_file=None)


@dataclass
class JobResult:
    """A finished job: its actor's layers and the record pool.json keeps of it (success
    shares, distances in metres, seconds, how it was made)."""

    key: ActorKey
    layers: Layers
    record: dict[str, Any]


def run_job(job: Job) -> list[JobResult]:
    """Make job's actors (the one function a backend runs): one, or a batch's."""
    if job.kind == "batch":
        return run_together([job_steps(_arrived(j)) for j in job.batch])
    return [drive(job_steps(_arrived(job)))]


def job_steps(job: Job) -> Steps[JobResult]:
    """The steps of an arrived job (see star.learning.steps)."""
    if job.kind == "transfer":
        return transfer_steps(job.spec, job.P, job.key.partition, dict(job.sources), job.rho,
                              job.fine_tune_seconds, job.run_dir)  # fmt: skip
    return train_steps(job.spec, job.P, job.key, job.run_dir)


def family_window(spec: TrainSpec, robot: Robot, P: int, key: ActorKey) -> Joint1Window | None:
    """The joint-1 window key's actor trains in (star.learning.arm_family), or None."""
    if key.inner:
        return _inner(robot, P, key).window
    return joint1_window(robot, P, key.partition) if spec.arm_families else None


def _inner(robot: Robot, P: int, key: ActorKey) -> InnerBand:
    """The inner band of an inner actor's sector (star.learning.arm_family.inner_band)."""
    band = inner_band(robot, P, key.partition)
    if band is None:
        raise ValueError(
            f"partition {key.partition} of {P} has no inner band (star.learning.arm_family)"
        )
    return band


def _env(
    spec: TrainSpec, robot: Robot, P: int, key: ActorKey, num_envs: int, group: int
) -> TorchReachEnv:
    w = family_window(spec, robot, P, key)
    return TorchReachEnv(
        robot,
        P,
        key.partition,
        num_envs,
        # a copy: PPO's alpha adaptation (AlphaAdapt) changes the env's config as it
        # trains, and spec.reach is shared by every job of a process
        replace(spec.reach),
        seed=spec.seed,
        bank_size=spec.bank_size,
        group=group,
        joint1_window=None if w is None else (w.lo, w.hi),
        r_xy_max=_inner(robot, P, key).r_xy_max if key.inner else None,
        r_xy_min=None if key.inner else spec.r_xy_min,
    )


def ppo_env(spec: TrainSpec, robot: Robot, P: int, key: ActorKey | int) -> TorchReachEnv:
    """The kinematic environment PPO trains key's actor in (an int: partition key's own),
    with spec's tasks and groups."""
    key = key if isinstance(key, ActorKey) else ActorKey(key)
    return _env(spec, robot, P, key, spec.ppo.num_envs, spec.ppo.group_size)


def train_partition(spec: TrainSpec, P: int, key: ActorKey, run_dir: str | None) -> JobResult:
    """Train key's actor (partition i of P, or i's inner actor on its inner band) by
    spec.trainer and measure it in physics."""
    return drive(train_steps(spec, P, key, run_dir))


def train_steps(spec: TrainSpec, P: int, key: ActorKey, run_dir: str | None) -> Steps[JobResult]:
    """train_partition's steps; its PPO run is yielded (see Steps)."""
    torch.set_num_threads(spec.threads)
    robot = load_robot(spec.robot)
    clock = Clock()
    extra: dict[str, Any] = {}
    window = family_window(spec, robot, P, key)
    if window is not None:
        extra["joint1_window"] = window.to_dict()
    fk_actor = None
    if spec.trainer in ("fk", "fk+ppo"):
        layers, fk_actor = _train_fk(spec, robot, P, key, run_dir, extra)
    if spec.trainer in ("ppo", "fk+ppo"):
        res = yield from clock.paused(_ppo_run(spec, robot, P, key, run_dir, fk_actor))
        extra["ppo_iterations"] = res.iterations
        extra["ppo_seconds"] = res.seconds
        extra["ppo_kinematic_success"] = res.success
        layers = res.layers
    extra["trainer"] = spec.trainer
    return _measured(spec, robot, P, key, layers, clock.seconds(), extra)


def _train_fk(
    spec: TrainSpec,
    robot: Robot,
    P: int,
    key: ActorKey,
    run_dir: str | None,
    extra: dict[str, Any],
) -> tuple[Layers, Actor]:
    """FK training of key's actor; its measurements go into `extra`."""
    env = _env(spec, robot, P, key, 1, 1)
    res = train_fk(
        env, spec.K, spec.fk, seed=spec.seed, run_dir=_sub(run_dir, "fk"), progress=f"{key}, FK:"
    )
    extra["fk_seconds"] = res.seconds
    extra["fk_kinematic_success"] = res.success
    return res.layers, res.actor


def _ppo_run(
    spec: TrainSpec,
    robot: Robot,
    P: int,
    key: ActorKey,
    run_dir: str | None,
    fk_actor: Actor | None,
) -> PPORun:
    """The PPO run of key's actor, from fk_actor where given (fk+ppo)."""
    env = ppo_env(spec, robot, P, key)
    warm = None
    cfg = spec.ppo
    if fk_actor is not None:
        # The FK actor reads every input and is already precise: keep all inputs and
        # start the exploration small (std e^-5 of the half range, about 0.02 rad).
        # (hard-task draws need a target-only actor, so they are off here)
        cfg = replace(
            spec.ppo,
            actor_inputs="all",
            init_log_std=min(spec.ppo.init_log_std, -5.0),
            hard_tasks=None,
        )

        def warm(actor: Actor) -> None:
            actor.net.load_state_dict(fk_actor.net.state_dict())

    return PPORun(env, spec.K, cfg, spec.seed, _sub(run_dir, "ppo"), warm, f"{key}, PPO:")


def _measured(
    spec: TrainSpec,
    robot: Robot,
    P: int,
    key: ActorKey,
    layers: Layers,
    train_s: float,
    extra: dict[str, Any],
) -> JobResult:
    """A trained actor's result: its layers and its success in MuJoCo physics (an inner
    actor on its inner band, a split sector's own actor on the rest); train_s in seconds."""
    band = {"r_xy_max_m": _inner(robot, P, key).r_xy_max} if key.inner else {}
    if not key.inner and spec.r_xy_min is not None:
        band = {"r_xy_min_m": spec.r_xy_min}
    ev = evaluate_actor(
        robot,
        layers,
        P,
        key.partition,
        n_targets=spec.eval_targets,
        max_inferences=spec.max_inferences,
        tau=spec.reach.tau,
        seed=spec.seed + 1,
        r_xy_max=band.get("r_xy_max_m"),
        r_xy_min=band.get("r_xy_min_m"),
    )
    record = {
        **band,
        "train_seconds": train_s,
        "success_rate": ev["success"],
        "success_one_shot": ev["success_one_shot"],
        "median_distance_m": ev["median_distance_m"],
        "p95_distance_m": ev["p95_distance_m"],
        "eval_targets": spec.eval_targets,
        **extra,
    }
    return JobResult(key, [(np.asarray(W), np.asarray(b)) for W, b in layers], record)


def transfer_partition(
    spec: TrainSpec,
    P: int,
    i: int,
    sources: dict[int, Layers],
    rho: float,
    max_seconds: float,
    run_dir: str | None,
) -> JobResult:
    """Partition i from trained partitions' actors (`sources`: partition -> layers; its
    wave neighbours and the seeds), turned into sector i (star.learning.transfer): every
    (neighbour, joint-1 shift) is checked on PPO's held-out targets of sector i
    (kinematic, one shot), the best kept and measured in physics like any partition; if
    that success (the one rho is about) is below rho, PPO fine-tunes it for at most
    max_seconds (s, stopping at rho) and it is measured again. Below rho means below by
    more than twice the measurement's standard error, so noise alone does not start a
    fine-tune."""
    return drive(transfer_steps(spec, P, i, sources, rho, max_seconds, run_dir))


def transfer_steps(
    spec: TrainSpec,
    P: int,
    i: int,
    sources: dict[int, Layers],
    rho: float,
    max_seconds: float,
    run_dir: str | None,
) -> Steps[JobResult]:
    """transfer_partition's steps; its fine-tune is yielded (see Steps)."""
    torch.set_num_threads(spec.threads)
    robot = load_robot(spec.robot)
    clock = Clock()
    key = ActorKey(i)
    env = ppo_env(spec, robot, P, key)
    layers, extra = _best_turned(spec, robot, P, i, sources, env)
    # The measurement has n tasks, so a partition as good as rho reads rho +- its standard
    # error; fine-tune only one that is below rho by more than twice that. (Until
    # 2026-12-18 the gate was the kinematic one-shot check, which fine-tuned turned UR5e
    # actors that physics put at 0.998, with up to 15 inferences, against rho = 0.99.)
    n = spec.eval_targets
    extra["fine_tune_below"] = rho - 2.0 * math.sqrt(rho * (1.0 - rho) / n)
    extra["kinematic_success_after"] = extra["kinematic_success_before"]
    turned = _measured(spec, robot, P, key, layers, clock.seconds(), extra)
    if turned.record["success_rate"] >= extra["fine_tune_below"] or max_seconds <= 0:
        return turned
    extra["physics_success_before"] = turned.record["success_rate"]
    run = _fine_tune(spec, robot, layers, env, rho, max_seconds, run_dir)
    res = yield from clock.paused(run)
    extra.update(ppo_iterations=res.iterations, ppo_seconds=res.seconds, trainer="turned+ppo")
    extra["kinematic_success_after"] = res.success
    return _measured(spec, robot, P, key, res.layers, clock.seconds(), extra)


def _best_turned(
    spec: TrainSpec,
    robot: Robot,
    P: int,
    i: int,
    sources: dict[int, Layers],
    env: TorchReachEnv,
) -> tuple[Layers, dict[str, Any]]:
    """The best of `sources` turned into sector i, on PPO's held-out tasks (kinematic,
    one shot), and the record of how it was chosen."""
    starts, targets = held_out_tasks(env, spec.ppo.eval_targets, spec.seed)
    cands = [
        (j, beta, turn_actor(robot, layers, j, i, P, beta))
        for j, layers in sorted(sources.items())
        for beta in joint_shifts(robot, j, i, P)
    ]
    dists = one_shot_checks([layers_to_torch(c[2]) for c in cands], env, starts, targets)
    scores = [(float((d <= spec.reach.tau).float().mean()), -float(d.median())) for d in dists]
    k = max(range(len(cands)), key=lambda c: scores[c])
    src, beta, layers = cands[k]
    window = family_window(spec, robot, P, ActorKey(i))
    extra: dict[str, Any] = {
        **({} if window is None else {"joint1_window": window.to_dict()}),
        "start_from": {"partition": src, "joint1_shift_rad": beta},
        "candidates": [
            {"partition": j, "joint1_shift_rad": b, "kinematic_success": sc[0]}
            for (j, b, _), sc in zip(cands, scores, strict=True)
        ],
        "kinematic_success_before": scores[k][0],
        "ppo_iterations": 0,
        "trainer": "turned",
    }
    return layers, extra


def _fine_tune(
    spec: TrainSpec,
    robot: Robot,
    layers: Layers,
    env: TorchReachEnv,
    rho: float,
    max_seconds: float,
    run_dir: str | None,
) -> PPORun:
    """The PPO run that fine-tunes a turned actor from a small exploration std, for at
    most max_seconds (s) or until rho."""
    cfg = spec.ppo
    # reads p_tar only (the default trainer's actors): keep it so; else read all inputs
    W0 = np.asarray(layers[0][0])
    target_only = not np.any(W0[:, : robot.dof + 3] != 0) and not np.any(W0[:, -1] != 0)
    ft = replace(
        cfg,
        init_log_std=WARM_LOG_STD,
        max_seconds=max_seconds,
        stop_success=rho,
        keep_best=True,
        actor_inputs="target" if target_only else "all",
        hard_tasks=cfg.hard_tasks if target_only else None,
    )

    def warm(actor: Actor) -> None:
        actor.import_layers(layers)

    return PPORun(env, spec.K, ft, spec.seed, _sub(run_dir, "ppo"), warm, "")


def _sub(run_dir: str | None, name: str) -> str | None:
    return None if run_dir is None else str(Path(run_dir) / name)


__all__ = [
    "WARM_LOG_STD",
    "Job",
    "JobFailed",
    "JobResult",
    "RobotFile",
    "StarVersionError",
    "arrived_robot",
    "batch_of",
    "check_star_version",
    "family_window",
    "job_steps",
    "keys_of",
    "trains_ppo_batched",
    "one_thread",
    "portable",
    "ppo_env",
    "robot_file_of",
    "run_job",
    "star_version",
    "train_partition",
    "train_steps",
    "transfer_partition",
    "transfer_steps",
]
