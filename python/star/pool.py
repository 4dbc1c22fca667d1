"""Weight pool on disk: one actor per azimuth partition plus metadata (paper Fig. 4, D).

Layout of a pool folder::

    pool.json              metadata (below), written atomically
    partition_0000.npz     actor of partition 0: arrays W0, b0, ..., W4, b4
    partition_0001.npz     ...
    partition_0383.inner.npz   the second actor of a split sector (below)

Each .npz holds float32 arrays only (loaded with allow_pickle=False): W_l of
shape (out, in) and b_l of shape (out,), so layer l computes
``y = W_l @ x + b_l``; tanh follows layers 0..3, layer 4 is linear and gives
the absolute target joint angles in radians (the runtime clips them to the
joint limits). Any observation normalisation or action scaling used in
training is already folded into W0/b0 and W4/b4, so the raw observation of
Eq. (2) (radians, metres) goes straight in.

pool.json: format/version, robot, dof, model file name and its sha256,
task-space bounds, P, K, precision, budget in bytes, layer sizes, trainer
name, training config, seed, command line, creation time, and for each
finished partition its file, the file's sha256, its measured success rate and
training time. A sector straight behind the base may carry a second actor for its
near targets (star.learning.arm_family.inner_band): its entry then holds ``inner`` with that
actor's file, sha256, records and ``r_xy_max_m``; the selector (WeightPool.select)
sends a target of the sector nearer than r_xy_max_m to the z axis to it. Actors are
addressed by key: sector i's own actor is key i, its inner actor key P + i. pool.json
is a typed record, PoolMeta (PartitionRecord, InnerRecord, TransferRecord,
EvaluationRecord: a field spec each, star.records' one validator; load_meta /
dump_meta, WeightPool.record), and loading checks all of it: a pool made for another
robot or a different model file, or a partition file that is missing, truncated or
altered, is an error (PoolError) that says what is wrong.

Only the process that owns the pool writes it (the partition search's parent
process, holding star.files.folder_lock on the folder); every write is a temp
file + os.replace, so a killed run leaves either the old or the new file, never
half a file. A partition is rewritten under the other of its two names
(partition_IIII.npz / partition_IIII.b.npz) and pool.json switches to it last,
so the pair stays consistent through a kill. Loading checks every field and
opens only regular files of the folder named as above (docs/training.md, "Weight
pool").
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from star.files import atomic_write_bytes, atomic_write_json, read_input
from star.hardware.sizing import layer_sizes
from star.kinematics.task_space import inside_radius, partition_of
from star.layers import Layers, layers_npz, npz_layers
from star.records import (
    BOOL,
    COUNT,
    INT,
    INTS_OR_NULL,
    LIST,
    NUMBER,
    NUMBERS,
    OBJECT,
    OBJECT_OR_NULL,
    POSITIVE,
    RATE,
    SHA256,
    STR,
    STR_OR_NULL,
    STRINGS,
    Kind,
    Record,
    int_in,
    is_number,
    one_of,
    plain,
    spec,
)

if TYPE_CHECKING:
    import torch

    from star.kinematics.robots import Robot

POOL_FORMAT = "star-weight-pool"
POOL_VERSION = 1
META_FILE = "pool.json"
N_LAYERS = 5


class PoolError(ValueError):
    """A weight pool is missing, inconsistent, corrupted, or made for another robot."""


def partition_file(i: int, alt: bool = False, inner: bool = False) -> str:
    """The file name of partition i (of its inner actor with `inner`): one of two, so that
    a partition is rewritten under the name not in use and pool.json switches to it last
    (a kill in between leaves the old pair intact)."""
    return f"partition_{i:04d}{'.inner' if inner else ''}{'.b' if alt else ''}.npz"


def check_layers(layers: Sequence[tuple[np.ndarray, np.ndarray]], dof: int, K: int) -> Layers:
    """Validate and convert an actor to float32 (W (out, in), b (out,)) pairs."""
    expect = layer_sizes(dof, K)
    if len(layers) != len(expect):
        raise PoolError(f"actor must have {len(expect)} layers, got {len(layers)}")
    out: Layers = []
    for li, ((W, b), (n_in, n_out)) in enumerate(zip(layers, expect, strict=True)):
        W = np.asarray(W, dtype=np.float32)
        b = np.asarray(b, dtype=np.float32)
        if W.shape != (n_out, n_in) or b.shape != (n_out,):
            raise PoolError(
                f"layer {li}: expected W {(n_out, n_in)} and b {(n_out,)}, "
                f"got W {W.shape} and b {b.shape}"
            )
        if not (np.isfinite(W).all() and np.isfinite(b).all()):
            raise PoolError(f"layer {li} has NaN or infinite weights")
        out.append((W, b))
    return out


def layers_to_torch(layers: Layers) -> torch.nn.Sequential:
    """nn.Sequential(Linear, Tanh, ..., Linear) holding a copy of `layers` (float32)."""
    import torch

    mods: list[torch.nn.Module] = []
    for li, (W, b) in enumerate(layers):
        lin = torch.nn.Linear(W.shape[1], W.shape[0])
        with torch.no_grad():
            lin.weight.copy_(torch.from_numpy(np.ascontiguousarray(W)))
            lin.bias.copy_(torch.from_numpy(np.ascontiguousarray(b)))
        mods.append(lin)
        if li < len(layers) - 1:
            mods.append(torch.nn.Tanh())
    return torch.nn.Sequential(*mods)


def layers_forward(layers: Layers, obs: np.ndarray) -> np.ndarray:
    """Reference float forward pass: obs (N, n+7) -> joint targets (N, n), radians."""
    x = np.asarray(obs, dtype=np.float64)
    for li, (W, b) in enumerate(layers):
        x = x @ W.T.astype(np.float64) + b.astype(np.float64)
        if li < len(layers) - 1:
            x = np.tanh(x)
    return x


# Far above any actor a budget of this project sizes (a 1 MiB fp32 network is ~1 MB),
# far below what would exhaust memory: a bigger file is not one we wrote.
MAX_PARTITION_BYTES = 64 << 20
MAX_META_BYTES = 64 << 20
# times WeightPool.actor reads pool.json again while a writer switches files under it
_READ_TRIES = 5
_PARTITION_NAME = re.compile(r"partition_[0-9]{4,}(\.inner)?(\.b)?\.npz")


def missing_meta(folder: Path) -> str:
    """Why folder is not a weight pool: its pool.json is missing, or not a plain file."""
    meta = folder / META_FILE
    there = meta.exists() or meta.is_symlink()
    why = "is not a regular file (a link, folder, FIFO or device)" if there else "not found"
    return f"{folder} is not a weight pool: {META_FILE} {why}"


def _read_meta(meta_path: Path) -> dict[str, Any]:
    """pool.json, checked against PoolMeta: one PoolError naming what is wrong."""
    if meta_path.is_symlink() or not meta_path.is_file():
        raise PoolError(missing_meta(meta_path.parent))
    try:
        data = read_input(
            meta_path, "pool file", MAX_META_BYTES, follow_links=False, error=PoolError
        )
    except FileNotFoundError:  # replaced between the check and the open
        raise PoolError(f"{meta_path.parent} is not a weight pool: {META_FILE} not found") from None
    try:
        meta = json.loads(data)
    except (ValueError, RecursionError) as exc:  # ValueError: JSON, UTF-8, a 4,300-digit int
        what = "nested too deeply" if isinstance(exc, RecursionError) else f"not valid JSON: {exc}"
        raise PoolError(f"{meta_path} is corrupted ({what})") from None
    PoolMeta.from_dict(meta, str(meta_path), error=PoolError)
    return meta


def load_meta(meta_path: str | os.PathLike) -> PoolMeta:
    """The PoolMeta of a pool.json file, checked (PoolError names what is wrong)."""
    return PoolMeta.from_dict(_read_meta(Path(meta_path)), str(meta_path), error=PoolError)


def dump_meta(meta: PoolMeta, meta_path: str | os.PathLike) -> None:
    """Write meta to meta_path atomically (as WeightPool.save_meta does)."""
    atomic_write_json(meta_path, meta.to_dict())


# The optional fields readers use (star pools, star-bench, plot-pool, --record) have a
# kind each: a malformed one is a PoolError like a malformed required field, so a reader
# skips that pool and names it, never crashes. Other keys are kept as they are (extra).
@dataclass(kw_only=True)
class PartitionRecord(Record):
    """pool.json's record of one actor: its file, the file's sha256, how well it does and
    how it was made (the trainer's other keys, say ``replaced``, are in ``extra``)."""

    file: str = spec(STR, required=True)
    sha256: str = spec(SHA256, required=True)
    success_rate: float | None = spec(RATE)
    success_one_shot: float | None = spec(RATE)
    kinematic_success_before: float | None = spec(RATE)
    kinematic_success_after: float | None = spec(RATE)
    ppo_iterations: int | None = spec(COUNT)
    eval_targets: int | None = spec(COUNT)
    train_seconds: float | None = spec(NUMBER)
    start_from: dict[str, Any] | None = spec(OBJECT)
    trainer: str | None = spec(STR)
    median_distance_m: float | None = spec(NUMBER)
    p95_distance_m: float | None = spec(NUMBER)
    fk_seconds: float | None = spec(NUMBER)
    fk_kinematic_success: float | None = spec(RATE)
    ppo_seconds: float | None = spec(NUMBER)
    ppo_kinematic_success: float | None = spec(RATE)
    # a split sector's own actor: trained and measured beyond its inner actor's band (m)
    r_xy_min_m: float | None = spec(NUMBER)
    joint1_window: dict[str, Any] | None = spec(OBJECT)
    fine_tune_below: float | None = spec(NUMBER)
    candidates: list[dict[str, Any]] | None = spec(LIST)
    stored_success_same_tasks: float | None = spec(RATE)
    from_search: bool | None = spec(BOOL)
    # the record it replaced, and those of retrained actors it beat (store.summary)
    replaced: dict[str, Any] | None = spec(OBJECT)
    retrained: list[dict[str, Any]] | None = spec(LIST)
    inner: InnerRecord | None = spec(OBJECT)

    @classmethod
    def _convert(
        cls, values: dict[str, Any], where: str, what: str, error: type[Exception]
    ) -> dict[str, Any]:
        if values.get("inner") is not None:
            values["inner"] = InnerRecord.from_dict(
                values["inner"], where, f"{what}inner actor's ", error
            )
        return values


_RADIUS = Kind("a radius in metres > 0", lambda v: is_number(v) and 0 < v < 1e3)


@dataclass(kw_only=True)
class InnerRecord(PartitionRecord):
    """The record of a sector's inner actor: a PartitionRecord with the radius (m) inside
    which the selector sends the sector's targets to it."""

    r_xy_max_m: float = spec(_RADIUS, required=True)


@dataclass(kw_only=True)
class EvaluationRecord(Record):
    """A whole-space or one-partition evaluation recorded by star eval --record."""

    partition: int | None = spec(INT)
    precision: str | None = spec(STR)
    targets: int | None = spec(POSITIVE)
    success: float | None = spec(RATE)
    success_one_shot: float | None = spec(RATE)
    median_distance_m: float | None = spec(NUMBER)
    tanh: str | None = spec(STR)
    command: str | None = spec(STR)
    seed: int | None = spec(INT)
    tau_m: float | None = spec(NUMBER)
    max_inferences: int | None = spec(INT)
    p95_distance_m: float | None = spec(NUMBER)
    physics: str | None = spec(STR_OR_NULL)
    created_unix: float | None = spec(NUMBER)


@dataclass(kw_only=True)
class TransferRecord(Record):
    """How a pool trained by transfer was made (star.learning.store.transfer_record): the
    settings asked for, the seed sectors once chosen, the bar rho it fine-tunes to, and
    the turned seed's kinematic success in each sector."""

    requested: dict[str, Any] = spec(OBJECT, required=True)
    seeds: list[int] | None = spec(INTS_OR_NULL)
    rho: float | None = spec(RATE)
    turned_seed0_kinematic_success: list[float] | None = spec(NUMBERS)


@dataclass(kw_only=True)
class PoolMeta(Record):
    """pool.json (the module docstring): the pool's identity, how it was made, and a
    PartitionRecord per finished partition (key: the partition's index)."""

    format: str = spec(one_of(POOL_FORMAT), required=True)
    version: int = spec(one_of(POOL_VERSION), required=True)
    robot: str = spec(STR, required=True)
    dof: int = spec(int_in(1, 64), required=True)
    model_file: str | None = spec(STR)
    model_sha256: str = spec(STR, required=True)
    task_space: dict[str, Any] | None = spec(OBJECT)
    P: int = spec(int_in(1, 2**31 - 1), required=True)
    K: int = spec(int_in(1, 1 << 20), required=True)
    precision: str = spec(one_of("fp32", "int16"), required=True)
    budget_bytes: int | None = spec(int_in(1, 2**63 - 1))
    layer_sizes: list[list[int]] | None = spec(LIST)
    trainer: str | None = spec(STR)
    train_config: dict[str, Any] | None = spec(OBJECT)
    seed: int | None = spec(INT)
    command: str | None = spec(STR)
    created_unix: float | None = spec(NUMBER)
    partitions: dict[int, PartitionRecord] = spec(OBJECT, required=True)
    rho: float | None = spec(RATE)
    search: dict[str, Any] | None = spec(OBJECT_OR_NULL)  # Algorithm 1's, if it ran
    training_fidelity: str | None = spec(STR)
    transfer: TransferRecord | None = spec(OBJECT)
    later_commands: list[str] | None = spec(STRINGS)  # the commands that continued it
    train_wall_seconds_runs: list[float] | None = spec(NUMBERS)
    train_wall_seconds_this_run: float | None = spec(NUMBER)
    train_wall_seconds_total: float | None = spec(NUMBER)
    training_seconds_total: float | None = spec(NUMBER)
    evaluations: list[EvaluationRecord] | None = spec(LIST)

    @classmethod
    def check(
        cls, obj: Any, where: str, what: str = "", error: type[Exception] = ValueError
    ) -> None:
        if not isinstance(obj, dict) or obj.get("format") != POOL_FORMAT:
            raise error(f"{where} is not a STAR weight pool (format {POOL_FORMAT!r})")
        if obj.get("version") != POOL_VERSION:
            raise error(
                f"{where}: pool format version {obj.get('version')} is not supported "
                f"(this STAR reads version {POOL_VERSION})"
            )
        parts = obj.get("partitions")
        if "partitions" in obj and not isinstance(parts, dict):
            raise error(f"{where}: partitions must be an object, got {type(parts).__name__}")
        super().check(obj, where, what, error)

    @classmethod
    def _convert(
        cls, values: dict[str, Any], where: str, what: str, error: type[Exception]
    ) -> dict[str, Any]:
        P, parts = values["P"], values["partitions"]
        if len(parts) > P:
            raise error(f"{where} lists {len(parts)} partitions but P is {P}")
        records: dict[int, PartitionRecord] = {}
        for k, e in parts.items():
            if not (k.isdigit() and str(int(k)) == k and int(k) < P):
                raise error(f"{where}: partition key {k!r} is not an index in [0, P)")
            _check_entry(where, f"partition {k}", e, int(k), inner=False, error=error)
            if "inner" in e:
                inner = e["inner"]
                _check_entry(where, f"partition {k}'s inner actor", inner, int(k), True, error)
                r = inner.get("r_xy_max_m")
                if not _RADIUS.ok(r):
                    raise error(
                        f"{where}: partition {k}'s inner actor needs r_xy_max_m, a radius in "
                        f"metres > 0, got {r!r}"
                    )
            records[int(k)] = PartitionRecord.from_dict(e, where, f"partition {k}'s ", error)
        values["partitions"] = records
        if values.get("transfer") is not None:
            values["transfer"] = TransferRecord.from_dict(
                values["transfer"], where, "transfer's ", error
            )
        if values.get("evaluations") is not None:
            evaluations = []
            for n, ev in enumerate(values["evaluations"]):
                if not isinstance(ev, dict):
                    raise error(f"{where}: evaluation {n} must be an object, got {ev!r}")
                evaluations.append(
                    EvaluationRecord.from_dict(ev, where, f"evaluation {n}'s ", error)
                )
            values["evaluations"] = evaluations
        return values

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        out["partitions"] = {str(i): e for i, e in out["partitions"].items()}
        return out

    def actor(self, key: int) -> PartitionRecord | None:
        """The record of key's actor (partition i, or P + i for its inner actor), or None."""
        e = self.partitions.get(key % self.P)
        return e if key < self.P or e is None else e.inner


def _check_entry(
    where: str, what: str, e: Any, i: int, inner: bool, error: type[Exception] = PoolError
) -> None:
    """An actor's record names one of its two file names and has a sha256."""
    names = (partition_file(i, inner=inner), partition_file(i, alt=True, inner=inner))
    if not isinstance(e, dict) or e.get("file") not in names:
        raise error(
            f"{where}: {what} must name its file {names[0]!r} or {names[1]!r}, "
            f"got {e.get('file') if isinstance(e, dict) else e!r}"
        )
    if not SHA256.ok(e.get("sha256")):
        raise error(f"{where}: {what} has no valid sha256")


def _read_partition_file(fpath: Path) -> bytes:
    """The bytes of a partition file: a regular file in the pool folder itself (no symlink,
    no device or pipe), at most MAX_PARTITION_BYTES; else PoolError before any read."""
    try:
        return read_input(
            fpath, "partition file", MAX_PARTITION_BYTES, follow_links=False, error=PoolError
        )
    except FileNotFoundError:
        raise PoolError(f"partition file {fpath} is missing") from None


class WeightPool:
    """A weight pool folder (see the module docstring for the format)."""

    def __init__(self, path: str | os.PathLike, meta: dict[str, Any]) -> None:
        self.path = Path(path)
        self.meta = meta
        self._radii: dict[int, float] | None = None  # inner_radii, kept until a write

    @property
    def record(self) -> PoolMeta:
        """pool.json as a typed record, checked (a snapshot of `meta`, the document that
        save_meta writes)."""
        return PoolMeta.from_dict(plain(self.meta), str(self.path / META_FILE), error=PoolError)

    # ---- creation / writing (single writer) --------------------------------------------
    @classmethod
    def create(
        cls,
        path: str | os.PathLike,
        *,
        robot: Robot,
        P: int,
        K: int,
        precision: str,
        budget_bytes: int,
        trainer: str,
        train_config: dict[str, Any],
        seed: int,
        command: str,
        task_space: dict[str, Any],
        extra: dict[str, Any] | None = None,
    ) -> WeightPool:
        """Start a new pool folder (or reuse an empty one); writes pool.json."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        meta: dict[str, Any] = {
            "format": POOL_FORMAT,
            "version": POOL_VERSION,
            "robot": robot.ref,
            "dof": int(robot.dof),
            "model_file": Path(robot.model_path).name,
            "model_sha256": robot.model_sha256,
            "task_space": task_space,
            "P": int(P),
            "K": int(K),
            "precision": precision,
            "budget_bytes": int(budget_bytes),
            "layer_sizes": [list(s) for s in layer_sizes(robot.dof, K)],
            "trainer": trainer,
            "train_config": train_config,
            "seed": int(seed),
            "command": command,
            "created_unix": time.time(),
            "partitions": {},
        }
        if extra:
            meta.update(extra)
        pool = cls(path, meta)
        pool.save_meta()
        return pool

    def save_meta(self) -> None:
        """Write `meta`, checked first: a writer never leaves a pool.json its reader
        refuses."""
        dump_meta(self.record, self.path / META_FILE)

    def write_partition(
        self, key: int, layers: Sequence[tuple[np.ndarray, np.ndarray]], **info: Any
    ) -> None:
        """Store the actor of key (partition i, or P + i for its inner actor, whose `info`
        must hold r_xy_max_m) atomically and record `info` (success_rate, ...)."""
        if not 0 <= key < 2 * self.P:
            raise PoolError(f"actor key must be in [0, {2 * self.P}), got {key}")
        i, inner = key % self.P, key >= self.P
        parts = self.meta["partitions"]
        if inner and str(i) not in parts:
            raise PoolError(f"partition {i} must be stored before its inner actor")
        if inner and not (isinstance(info.get("r_xy_max_m"), float) and info["r_xy_max_m"] > 0):
            raise PoolError(f"the inner actor of partition {i} needs r_xy_max_m > 0 (metres)")
        layers = check_layers(layers, self.dof, self.K)
        data = layers_npz(layers)
        stored = parts.get(str(i), {})
        old = (stored.get("inner", {}) if inner else stored).get("file")
        name = partition_file(i, alt=old == partition_file(i, inner=inner), inner=inner)
        entry = {"file": name, "sha256": hashlib.sha256(data).hexdigest()}
        entry.update(info)
        # the record is checked before anything is written (save_meta checks it all again)
        what = f"partition {i}'s " + ("inner actor's " if inner else "")
        record = InnerRecord if inner else PartitionRecord
        record.from_dict(plain(entry), str(self.path / META_FILE), what, PoolError)
        atomic_write_bytes(self.path / name, data)
        if inner:
            parts[str(i)] = {**stored, "inner": entry}
        else:
            parts[str(i)] = {**entry, **({"inner": stored["inner"]} if "inner" in stored else {})}
        self.save_meta()  # the switch: until here pool.json names the old, intact file
        self._radii = None
        if old is not None and old != name:
            (self.path / old).unlink(missing_ok=True)

    def remove_strays(self) -> list[str]:
        """Delete what a killed writer may have left: temporary files and partition files
        pool.json does not name. Call it only while holding the pool's folder lock."""
        named = {e["file"] for e in self.meta["partitions"].values()}
        named |= {e["inner"]["file"] for e in self.meta["partitions"].values() if "inner" in e}
        gone = []
        for f in self.path.iterdir():
            stray_tmp = f.name.startswith(".") and f.name.endswith(".tmp")
            stray_npz = _PARTITION_NAME.fullmatch(f.name) and f.name not in named
            if (stray_tmp or stray_npz) and (f.is_file() or f.is_symlink()):
                f.unlink()
                gone.append(f.name)
        return gone

    # ---- reading -----------------------------------------------------------------------
    @classmethod
    def load(
        cls, path: str | os.PathLike, robot: Robot | str | None = None, check_model: bool = True
    ) -> WeightPool:
        """Open a pool; `robot` (a name, path, ref or Robot) must be the arm it was made for.

        With check_model, the robot's model file must have the sha256 recorded in the
        pool (a pool trained on another model file is refused).
        """
        path = Path(path)
        meta_path = path / META_FILE
        if not meta_path.is_file():
            raise PoolError(missing_meta(path))
        pool = cls(path, _read_meta(meta_path))
        if robot is not None or check_model:
            pool.robot(robot, check_model=check_model)
        return pool

    def robot(self, robot: Robot | str | None = None, check_model: bool = True) -> Robot:
        """The Robot this pool was made for, with the pool's floor: rebuilt from its
        recorded ref, or `robot` (a name, path or ref of the same arm, say its file moved
        elsewhere; or a Robot). PoolError when it is another arm or another model file."""
        from star.kinematics.robots import load_robot, parse_ref  # torch: only here

        meta = self.meta
        src, ee, lock, floor = parse_ref(meta["robot"])
        if isinstance(robot, str):  # the ee, locks and floor are the pool's
            g_src, g_ee, g_lock, g_floor = parse_ref(robot)
            if g_floor is not None and g_floor != floor:
                raise PoolError(
                    f"pool {self.path} was trained with the floor at {floor} (m, None: no "
                    f"floor), not {g_floor}: its task space is fixed; retrain for another"
                )
            r = load_robot(g_src, ee=g_ee or ee, lock=g_lock or lock, floor=floor)
        elif robot is not None:
            r = robot
        else:
            try:
                r = load_robot(meta["robot"])
            except (OSError, ValueError) as exc:
                raise PoolError(
                    f"pool {self.path} was made for robot {meta['robot']!r}, which cannot be "
                    f"loaded ({exc}); pass the arm's file with --robot PATH"
                ) from None
        r_src, r_ee, r_lock, _ = parse_ref(r.ref)
        # a file may have moved or been renamed (same name, or same bytes: the sha256 is
        # checked below); a shipped name may not
        same_source = r_src == src or (
            "/" in src
            and (Path(r_src).name == Path(src).name or r.model_sha256 == meta["model_sha256"])
        )
        if not (same_source and (r_ee, r_lock) == (ee, lock) and r.dof == int(meta["dof"])):
            raise PoolError(f"pool {self.path} was made for robot {meta['robot']!r}, not {r.ref!r}")
        if check_model and r.model_sha256 != meta["model_sha256"]:
            raise PoolError(
                f"pool {self.path} was trained on a different model file for {r.name} "
                f"(sha256 {meta['model_sha256'][:12]}..., current {r.model_path} has "
                f"{r.model_sha256[:12]}...); retrain the pool for this model"
            )
        return r

    @property
    def robot_name(self) -> str:
        return self.meta["robot"]

    @property
    def dof(self) -> int:
        return int(self.meta["dof"])

    @property
    def P(self) -> int:
        return int(self.meta["P"])

    @property
    def K(self) -> int:
        return int(self.meta["K"])

    @property
    def precision(self) -> str:
        return self.meta["precision"]

    def finished(self) -> list[int]:
        """Indices of the partitions stored so far, ascending."""
        return sorted(int(k) for k in self.meta["partitions"])

    def finished_keys(self) -> list[int]:
        """Keys of the actors stored so far: the partitions, then P + i for each inner
        actor, ascending."""
        parts = self.meta["partitions"]
        return self.finished() + sorted(self.P + int(k) for k, e in parts.items() if "inner" in e)

    def is_complete(self) -> bool:
        return len(self.meta["partitions"]) == self.P

    def inner_radii(self) -> dict[int, float]:
        """Partition -> r_xy_max_m (m) of every partition with an inner actor (read once:
        the selector asks on every inference)."""
        if self._radii is None:
            parts = self.meta["partitions"]
            self._radii = {
                int(k): float(e["inner"]["r_xy_max_m"]) for k, e in parts.items() if "inner" in e
            }
        return dict(self._radii)

    def select(self, xyz: np.ndarray | list | tuple) -> np.ndarray | int:
        """The weight selector: the actor key of each target (metres), its azimuth
        sector i (star.kinematics.task_space.partition_of), or P + i where sector i has an inner
        actor and the target lies nearer than its r_xy_max_m to the z axis (x^2 + y^2 < r^2,
        task_space.inside_radius). Both rules are exact integer arithmetic, the same in
        the C++ core and the exported C header, whose star_select_network returns these
        keys too (docs/embedded.md). An int for one point, else an int64 array."""
        part = partition_of(xyz, self.P)
        radii = self.inner_radii()
        if not radii:
            return part
        pts = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        parts = np.atleast_1d(np.asarray(part, dtype=np.int64))
        keys = parts.copy()
        for i, r in radii.items():
            at = np.flatnonzero(parts == i)
            if at.size:
                keys[at[inside_radius(pts[at], r)]] += self.P
        return int(keys[0]) if np.ndim(part) == 0 else keys

    def info(self, key: int) -> dict[str, Any]:
        """The record of key's actor (partition i, or P + i for its inner actor)."""
        i = key % self.P if 0 <= key < 2 * self.P else key
        e = self.meta["partitions"].get(str(i))
        if key >= self.P and e is not None:
            e = e.get("inner")
        if e is None:
            what = f"partition {i}" if key < self.P else f"an inner actor for partition {i}"
            raise PoolError(
                f"{what} is not in pool {self.path} (finished: {self.finished()[:10]}"
                f"{'...' if len(self.finished()) > 10 else ''})"
            )
        return e

    def actor(self, key: int) -> Layers:
        """The actor of key (partition i, or P + i for its inner actor) as
        [(W (out, in) float32, b (out,) float32)] x 5.

        A writer beside us (star train --retrain) may have switched pool.json to a new
        file since we read it, removing or reusing the file our copy names: then we read
        pool.json again and load the new pair. Only a file that fails its check against
        the current pool.json is an error."""
        for _ in range(_READ_TRIES):
            try:
                return self._read_actor(self.info(key))
            except PoolError:
                if not self._reread_meta():
                    raise
        raise PoolError(f"pool {self.path} kept changing while it was read; load it again")

    def _reread_meta(self) -> bool:
        """Take pool.json's current partitions; False if they are the ones we hold.
        PoolError if the pool itself changed (another robot, P, K or precision)."""
        meta = _read_meta(self.path / META_FILE)
        if meta["partitions"] == self.meta["partitions"]:
            return False
        same = ("robot", "dof", "model_sha256", "P", "K", "precision")
        changed = [k for k in same if meta[k] != self.meta[k]]
        if changed:
            raise PoolError(
                f"pool {self.path} changed since it was loaded ({', '.join(changed)}); "
                "load it again"
            )
        self.meta, self._radii = meta, None
        return True

    def _read_actor(self, entry: dict[str, Any]) -> Layers:
        fpath = self.path / entry["file"]
        data = _read_partition_file(fpath)
        if hashlib.sha256(data).hexdigest() != entry["sha256"]:
            raise PoolError(
                f"partition file {fpath} is corrupted or truncated (sha256 does not match "
                f"pool.json)"
            )
        try:
            layers = npz_layers(data, N_LAYERS)
        except Exception as exc:  # zipfile.BadZipFile, ValueError, KeyError, EOFError, ...
            raise PoolError(
                f"partition file {fpath} cannot be read ({type(exc).__name__}: {exc})"
            ) from None
        return check_layers(layers, self.dof, self.K)

    def torch_actor(self, i: int) -> torch.nn.Sequential:
        """Partition i's actor as a float32 torch nn.Sequential (raw Eq. (2) obs in)."""
        return layers_to_torch(self.actor(i))
