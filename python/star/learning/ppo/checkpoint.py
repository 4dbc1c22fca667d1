"""A run's checkpoint.pt: everything needed to continue a stopped run exactly where it
was (same seed, threads and CPU: the same weights as a run never stopped).

Entries: CHECKPOINT_KEYS (the networks, the optimiser, the iteration, the training
seconds, the log history, K), the random generators, the env's state and its bank's draw
weights, the config's record, the seed, the warm start's sha256, and each research
option's own entries (Strategy.save: "ema", "best", "sensitivity"), which a run
without that option ignores.
"""

from __future__ import annotations

import os
import pickle
import sys
from pathlib import Path
from typing import Any

import torch

from star.learning.ppo.log import start_log
from star.learning.ppo.state import Run

CHECKPOINT_KEYS = ("actor", "critic", "optimizer", "iteration", "seconds", "history", "K")

# PPOConfig record keys a continued run may change: how long it runs and how often it saves.
_CONTINUE_MAY_CHANGE = ("max_iterations", "max_seconds", "stop_success", "checkpoint_every")


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A run's checkpoint.pt, loaded with torch's weights-only unpickler (tensors, plain
    containers and numbers; no other object is ever built, so a shared run folder cannot
    carry code that runs on resume). Anything else is a ValueError saying so."""
    try:
        ck = torch.load(path, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(
            f"{path} is not a STAR training checkpoint that can be loaded safely "
            f"({first[:200]}); move it away to start the run afresh"
        ) from None
    if not isinstance(ck, dict) or any(k not in ck for k in CHECKPOINT_KEYS):
        raise ValueError(
            f"{path} is not a STAR training checkpoint (it lacks "
            f"{[k for k in CHECKPOINT_KEYS if not isinstance(ck, dict) or k not in ck]}); "
            "move it away to start the run afresh"
        )
    return ck


def save_checkpoint(run: Run, ckpt_path: Path | None, seconds: float) -> None:
    """Write the checkpoint atomically (a temporary file, then a rename)."""
    if ckpt_path is None:
        return
    env = run.env
    tmp = ckpt_path.with_suffix(".tmp")
    priority = env.bank.priority
    ck = {
        # clones: in a batch (star.learning.ppo.batched) the weights are views of every
        # run's stacked rows, and torch.save would write the whole stack
        "actor": {k: v.clone() for k, v in run.actor.state_dict().items()},
        "critic": run.critic.state_dict(),
        "optimizer": run.opt.state_dict(),
        "iteration": run.it,
        "seconds": seconds,
        "history": run.history,
        "torch_rng": torch.get_rng_state(),
        "env_rng": env.rng.bit_generator.state,
        "env_state": {"q": env.q, "p": env.p, "tar": env.tar, "t": env.t},
        "bank_priority": None if priority is None else torch.from_numpy(priority),
        "config": run.cfg.to_dict(),
        "K": run.K,
        "seed": run.seed,
        "start_sha256": run.start_sha256,
    }
    for part in run.parts:
        ck.update(part.save())
    torch.save(ck, tmp)
    os.replace(tmp, ckpt_path)


def start(run: Run, ckpt_path: Path | None, log_path: Path | None) -> torch.Tensor:
    """Continue from the checkpoint if there is one (another run's is set aside), else
    reset the env; the first observation."""
    if ckpt_path is None or not ckpt_path.is_file():
        start_log(log_path)
        return run.env.reset()
    ck = load_checkpoint(ckpt_path)
    if not _continues(ck, run):
        _set_aside(ckpt_path, log_path)
        return start(run, ckpt_path, log_path)
    _load_networks(run, ck, ckpt_path)
    run.it, run.seconds_before, run.history = ck["iteration"], ck["seconds"], ck["history"]
    for part in run.parts:
        part.load(run, ck)
    env = run.env
    if ck.get("bank_priority") is not None:
        share = 0.0 if run.cfg.hard_tasks is None else run.cfg.hard_tasks.share
        env.bank.set_priority(ck["bank_priority"].numpy(), share)
    torch.set_rng_state(ck["torch_rng"])
    env.rng.bit_generator.state = ck["env_rng"]
    env.q, env.p, env.tar, env.t = (ck["env_state"][k] for k in ("q", "p", "tar", "t"))
    start_log(log_path, run.history)  # rows logged after the checkpoint are redone
    return env.obs()


def _load_networks(run: Run, ck: dict[str, Any], ckpt_path: Path) -> None:
    try:
        run.actor.load_state_dict(ck["actor"])
        run.critic.load_state_dict(ck["critic"])
        run.opt.load_state_dict(ck["optimizer"])
    except (RuntimeError, ValueError) as exc:  # another robot, K or critic width
        raise ValueError(
            f"{ckpt_path} holds a run of another shape (K={ck.get('K')}, not {run.K}, or "
            f"another robot or critic width), so it cannot be continued; use an empty "
            f"run folder ({str(exc).splitlines()[0]})"
        ) from exc


def _continues(ck: dict[str, Any], run: Run) -> bool:
    """Whether checkpoint ck is this run's, stopped. A run given no warm start continues
    any checkpoint of its shape; a warm-started one only its own: the same starting actor
    (checkpoints from before that was recorded: the same config but for the run length)."""
    if not run.start_sha256:
        return True
    if "start_sha256" in ck:
        return bool(ck["start_sha256"] == run.start_sha256)
    mine, theirs = run.cfg.to_dict(), dict(ck.get("config") or {})
    for k in _CONTINUE_MAY_CHANGE:
        mine.pop(k, None)
        theirs.pop(k, None)
    return not theirs or theirs == mine


def _set_aside(ckpt_path: Path, log_path: Path | None) -> None:
    """Another run's checkpoint (say, a fine-tune the folder held before this partition
    was trained another way): renamed, not deleted, and this run starts afresh."""
    for path in (ckpt_path, log_path):
        if path is not None and path.is_file():
            os.replace(path, path.with_name(path.stem + ".superseded" + path.suffix))
    print(
        f"star: {ckpt_path} is another run's (another start or settings): kept as "
        f"{ckpt_path.stem}.superseded{ckpt_path.suffix}, this run starts afresh",
        file=sys.stderr,
    )


__all__ = ["CHECKPOINT_KEYS", "load_checkpoint", "save_checkpoint", "start"]
