"""Ray as a job runner backend (star.learning.runner.Backend): each job a Ray task, on a
local Ray instance or on a cluster (`star train ... --backend ray [--address ADDR]`).

Ray is an optional extra (`pip install ".[ray]"`), imported only here and only when this
backend is made. What the design leans on (docs/training.md, "Training on a cluster"):
- a job is a pure, seeded function of its Job record (star.learning.jobs), so a task Ray
  reruns on another worker gives the same actor; the driver alone writes the pool;
- a task whose worker (or node) dies is retried by Ray up to `max_retries` times; once
  those are spent, `wait()` raises JobFailed naming the actor, and the runner carries on
  with every job that does not start from it (a rerun of the command trains it);
- a task whose own code raises is not retried (retry_exceptions=False: it would fail the
  same way) but reported, with the exception, the same way;
- nothing is read from a shared file system: a job travels with its spec (configurations
  and seed), the stored actors it starts from and, for a user's arm, the arm file's bytes
  (star.learning.jobs.portable); results come back as arrays and records. A worker that
  runs another star than the driver refuses the job (StarVersionError), naming both.

The generic part (ray_init, remote, why_failed; RayTasks: calls of any one function as
tasks, each carrying the driver's star_version()) serves the commands whose work is not a
pool's Jobs: the baselines' training (star.paper.baselines) and the Fig. 3 sweep points.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from star.learning.jobs import (
    Job,
    JobFailed,
    JobResult,
    StarVersionError,
    check_star_version,
    one_thread,
    portable,
    run_job,
    star_version,
)

MAX_RETRIES = 3  # Ray's default: reruns of a task whose worker died


def import_ray() -> Any:
    """The ray module, or a ValueError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            '--backend ray needs Ray, an optional extra: pip install ".[ray]" '
            '(or pip install "star-robotics[ray]")'
        ) from None
    return ray


def ray_init(address: str | None = None, num_cpus: int | None = None) -> tuple[Any, bool]:
    """(the ray module, whether this call started Ray): join the cluster at address
    ("HEAD:6379"), or start a local instance of num_cpus CPUs (None: the machine's); an
    instance this process already joined is used as it is."""
    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        if address is not None:
            ray.init(address=address, log_to_driver=True)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False)
    return ray, started


def cluster_cpus(ray: Any) -> int:
    """The CPUs of the cluster Ray has joined (at least 1)."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def remote(ray: Any, fn: Callable[..., Any], max_retries: int = MAX_RETRIES, cpus: int = 1) -> Any:
    """fn as a Ray task of `cpus` CPUs: rerun up to max_retries times where its worker
    dies, never where its own code raises (it would fail the same way)."""
    return ray.remote(num_cpus=cpus, max_retries=max_retries, retry_exceptions=False)(fn)


def why_failed(ray: Any, exc: Exception, max_retries: int) -> str:
    """What a task's failure (ray.get's exception) means, in words."""
    if isinstance(exc, ray.exceptions.RayTaskError):  # the task's own code raised
        cause = exc.cause if exc.cause is not None else exc
        if isinstance(cause, StarVersionError):
            return f"refused: {cause}"
        return f"raised {type(cause).__name__}: {cause} (not retried: it would fail the same way)"
    return f"its worker died on each of {max_retries + 1} tries ({type(exc).__name__})"


def _versioned(driver: str, fn: Callable[..., Any], *args: Any) -> Any:
    """On a worker: fn(*args), refused where the driver runs another star."""
    check_star_version(driver)
    return fn(*args)


class TaskFailed(RuntimeError):
    """A RayTasks call failed for good; tag: the one it was submitted with."""

    def __init__(self, tag: Any, why: str) -> None:
        super().__init__(f"{tag}: {why}")
        self.tag, self.why = tag, why


class RayTasks:
    """Calls of fn as Ray tasks, each submitted under a tag (for commands whose work is
    not a pool's Jobs: the baselines' training, the Fig. 3 sweep points). Each call
    carries the driver's star_version() (a worker with another refuses it); its
    arguments and result travel by value, so nothing needs a shared file system.

    address, num_cpus: as ray_init; cpus: each task's CPUs; slots: the cluster's CPUs
    when it starts, divided by cpus (how many calls run at once)."""

    def __init__(
        self,
        fn: Callable[..., Any],
        address: str | None = None,
        num_cpus: int | None = None,
        max_retries: int = MAX_RETRIES,
        cpus: int = 1,
    ) -> None:
        self._ray, self._started = ray_init(address, num_cpus)
        self.slots = max(1, cluster_cpus(self._ray) // cpus)
        self.max_retries = max_retries
        self._fn = fn
        self._task = remote(self._ray, _versioned, max_retries, cpus)
        self._running: dict[Any, Any] = {}  # ObjectRef -> its tag

    @property
    def running(self) -> int:
        return len(self._running)

    def submit(self, tag: Any, *args: Any) -> None:
        self._running[self._task.remote(star_version(), self._fn, *args)] = tag

    def wait(self) -> tuple[Any, Any]:
        """(tag, result) of the next call to finish; TaskFailed where it failed for good."""
        ray = self._ray
        ready, _ = ray.wait(list(self._running), num_returns=1)
        tag = self._running.pop(ready[0])
        try:
            return tag, ray.get(ready[0])
        except ray.exceptions.RayError as exc:
            raise TaskFailed(tag, why_failed(ray, exc, self.max_retries)) from None

    def close(self) -> None:
        _close(self._ray, self._running, self._started)
        self._running, self._started = {}, False


def _close(ray: Any, running: dict[Any, Any], started: bool) -> None:
    for ref in running:
        ray.cancel(ref, force=True)
    if started and ray.is_initialized():
        ray.shutdown()


class RayBackend:
    """Jobs as Ray tasks of one CPU each. address: a running cluster's ("HEAD:6379"), or
    None for a local instance of num_cpus CPUs (None: the machine's); an instance this
    process already joined is used as it is. slots: the cluster's CPUs when it starts.

    fn: the function a task runs (run_job; a test swaps in one that kills its worker)."""

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        max_retries: int = MAX_RETRIES,
        fn: Callable[[Job], list[JobResult]] = run_job,
    ) -> None:
        self._ray, self._started = ray_init(address, num_cpus)
        self.slots = cluster_cpus(self._ray)
        self.max_retries = max_retries
        self._task = remote(self._ray, fn, max_retries)
        self._running: dict[Any, Job] = {}  # ObjectRef -> its job

    def submit(self, job: Job) -> None:
        self._running[self._task.remote(portable(one_thread(job)))] = job

    def wait(self) -> list[JobResult]:
        ray = self._ray
        ready, _ = ray.wait(list(self._running), num_returns=1)
        ref = ready[0]
        job = self._running.pop(ref)
        try:
            return list(ray.get(ref))
        except ray.exceptions.RayError as exc:  # its own code raised, or its worker died
            raise JobFailed(job.key, why_failed(ray, exc, self.max_retries)) from None

    def close(self) -> None:
        _close(self._ray, self._running, self._started)
        self._running, self._started = {}, False


__all__ = [
    "MAX_RETRIES",
    "RayBackend",
    "RayTasks",
    "TaskFailed",
    "cluster_cpus",
    "import_ray",
    "ray_init",
    "remote",
    "why_failed",
]
