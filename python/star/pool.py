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
addressed by key: sector i's own actor is key i, its inner actor key P + i. Loading
checks all of it: a pool made for another robot or a different model file, or a
partition file that is missing, truncated or altered, is an error (PoolError) that
says what is wrong.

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
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from star.files import atomic_write_bytes, atomic_write_json, read_input
from star.layers import Layers, layers_npz, npz_layers

if TYPE_CHECKING:
    import torch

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
    from star.hardware.sizing import layer_sizes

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
_SHA256 = re.compile(r"[0-9a-f]{64}")
_PARTITION_NAME = re.compile(r"partition_[0-9]{4,}(\.inner)?(\.b)?\.npz")


def missing_meta(folder: Path) -> str:
    """Why folder is not a weight pool: its pool.json is missing, or not a plain file."""
    meta = folder / META_FILE
    there = meta.exists() or meta.is_symlink()
    why = "is not a regular file (a link, folder, FIFO or device)" if there else "not found"
    return f"{folder} is not a weight pool: {META_FILE} {why}"


def _read_meta(meta_path: Path) -> dict[str, Any]:
    """pool.json, checked field by field: one PoolError naming what is wrong."""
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
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        what = "nested too deeply" if isinstance(exc, RecursionError) else f"not valid JSON: {exc}"
        raise PoolError(f"{meta_path} is corrupted ({what})") from None
    if not isinstance(meta, dict) or meta.get("format") != POOL_FORMAT:
        raise PoolError(f"{meta_path} is not a STAR weight pool (format {POOL_FORMAT!r})")
    if meta.get("version") != POOL_VERSION:
        raise PoolError(
            f"{meta_path}: pool format version {meta.get('version')} is not supported "
            f"(this STAR reads version {POOL_VERSION})"
        )
    for key in ("robot", "dof", "model_sha256", "P", "K", "precision", "partitions"):
        if key not in meta:
            raise PoolError(f"{meta_path} lacks the field {key!r}")
    for key, top in (("P", 2**31 - 1), ("K", 1 << 20), ("dof", 64)):
        v = meta[key]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= top:
            raise PoolError(f"{meta_path}: {key} must be an integer in [1, {top}], got {v!r}")
    if not isinstance(meta["robot"], str) or meta["precision"] not in ("fp32", "int16"):
        raise PoolError(f"{meta_path}: robot must be a name and precision fp32 or int16")
    parts = meta["partitions"]
    if not isinstance(parts, dict):
        raise PoolError(f"{meta_path}: partitions must be an object, got {type(parts).__name__}")
    if len(parts) > meta["P"]:
        raise PoolError(f"{meta_path} lists {len(parts)} partitions but P is {meta['P']}")
    for k, e in parts.items():
        if not (k.isdigit() and str(int(k)) == k and int(k) < meta["P"]):
            raise PoolError(f"{meta_path}: partition key {k!r} is not an index in [0, P)")
        _check_entry(meta_path, f"partition {k}", e, int(k), inner=False)
        if isinstance(e, dict) and "inner" in e:
            _check_entry(meta_path, f"partition {k}'s inner actor", e["inner"], int(k), True)
            r = e["inner"].get("r_xy_max_m")
            if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0 < r < 1e3:
                raise PoolError(
                    f"{meta_path}: partition {k}'s inner actor needs r_xy_max_m, a radius in "
                    f"metres > 0, got {r!r}"
                )
    _check_optional(meta_path, "", meta, _OPTIONAL_TOP)
    evaluations = meta.get("evaluations", [])
    for n, ev in enumerate(evaluations):
        if not isinstance(ev, dict):
            raise PoolError(f"{meta_path}: evaluation {n} must be an object, got {ev!r}")
        _check_optional(meta_path, f"evaluation {n}'s ", ev, _OPTIONAL_EVALUATION)
    return meta


# The optional fields readers use (star pools, star-bench, plot-pool, --record), each
# with the kind it must have when present: a malformed one is a PoolError like a
# malformed required field, so a reader skips that pool and names it, never crashes.
_KINDS: dict[str, tuple[str, Any]] = {
    "count": ("an integer >= 0", lambda v: _is_int(v) and v >= 0),
    "int": ("an integer or null", lambda v: v is None or _is_int(v)),
    "rate": ("a number in [0, 1] or null", lambda v: v is None or (_is_num(v) and 0 <= v <= 1)),
    "number": ("a finite number or null", lambda v: v is None or _is_num(v)),
    "str": ("a string", lambda v: isinstance(v, str)),
    "object": ("an object", lambda v: isinstance(v, dict)),
    "list": ("a list", lambda v: isinstance(v, list)),
}
_OPTIONAL_TOP = {
    "budget_bytes": "count",
    "trainer": "str",
    "command": "str",
    "model_file": "str",
    "created_unix": "number",
    "task_space": "object",
    "train_config": "object",
    "transfer": "object",
    "rho": "rate",
    "evaluations": "list",
    "train_wall_seconds_this_run": "number",
    "train_wall_seconds_total": "number",
}
_OPTIONAL_ENTRY = {
    "success_rate": "rate",
    "success_one_shot": "rate",
    "kinematic_success_before": "rate",
    "kinematic_success_after": "rate",
    "ppo_iterations": "count",
    "eval_targets": "count",
    "train_seconds": "number",
    "start_from": "object",
    "trainer": "str",
}
_OPTIONAL_EVALUATION = {
    "partition": "int",
    "precision": "str",
    "targets": "int",
    "success": "rate",
    "success_one_shot": "rate",
    "median_distance_m": "number",
    "tanh": "str",
    "command": "str",
}


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _check_optional(meta_path: Path, what: str, obj: dict, schema: dict[str, str]) -> None:
    for key, kind in schema.items():
        desc, ok = _KINDS[kind]
        if key in obj and not ok(obj[key]):
            raise PoolError(f"{meta_path}: {what}{key} must be {desc}, got {obj[key]!r}")


def _check_entry(meta_path: Path, what: str, e: Any, i: int, inner: bool) -> None:
    names = (partition_file(i, inner=inner), partition_file(i, alt=True, inner=inner))
    if not isinstance(e, dict) or e.get("file") not in names:
        raise PoolError(
            f"{meta_path}: {what} must name its file {names[0]!r} or {names[1]!r}, "
            f"got {e.get('file') if isinstance(e, dict) else e!r}"
        )
    if not isinstance(e.get("sha256"), str) or not _SHA256.fullmatch(e["sha256"]):
        raise PoolError(f"{meta_path}: {what} has no valid sha256")
    _check_optional(meta_path, f"{what}'s ", e, _OPTIONAL_ENTRY)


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

    # ---- creation / writing (single writer) --------------------------------------------
    @classmethod
    def create(
        cls,
        path: str | os.PathLike,
        *,
        robot: Any,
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
        from star.hardware.sizing import layer_sizes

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
        atomic_write_json(self.path / META_FILE, self.meta)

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
        atomic_write_bytes(self.path / name, data)
        entry = {"file": name, "sha256": hashlib.sha256(data).hexdigest()}
        entry.update(info)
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
        cls, path: str | os.PathLike, robot: Any | str | None = None, check_model: bool = True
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

    def robot(self, robot: Any | str | None = None, check_model: bool = True) -> Any:
        """The Robot this pool was made for, with the pool's floor: rebuilt from its
        recorded ref, or `robot` (a name, path or ref of the same arm, say its file moved
        elsewhere; or a Robot). PoolError when it is another arm or another model file."""
        from star.kinematics.robots import load_robot, parse_ref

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
        from star.kinematics.task_space import inside_radius, partition_of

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
