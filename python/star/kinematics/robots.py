"""Robot models: compiled MuJoCo arms, joint limits, batched torch FK and the PD servo.

Units: metres, radians, seconds (simulated seconds for :meth:`Robot.settle`).

``load_robot(name)`` compiles ``models/<name>.xml`` once and returns a cached
:class:`Robot`; ``load_robot(path, ee=..., lock=..., floor=...)`` imports a user's MJCF or
URDF arm (star.kinematics.arm_import) and locks joints. Every robot carries ``ref``, the
one string ``load_robot`` rebuilds it from (recorded in pools and train specs).

Forward kinematics (:meth:`Robot.fk`) is built by walking the compiled
``MjModel``'s own kinematic tree (``body_pos``, ``body_quat``, ``jnt_pos``, ``jnt_axis``,
``qpos0``, ``site_pos``), so it cannot drift from the MJCF file: there is no second,
hand-typed table. The chain is reduced at load time to

    ee = F_0 Rz(q_1) F_1 Rz(q_2) ... F_{n-1} Rz(q_n) p_tip,

with constant rigid transforms F_k (each hinge axis rotated onto z), and evaluated from
the tip inwards on a point, which costs one planar rotation and one 3x3 affine map per
joint and batch.

The cached ``Robot`` and its ``MjModel`` are shared by every caller of ``load_robot``:
do not modify the model in place (copy it: ``copy.copy(robot.model)``).
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar, overload

import mujoco
import numpy as np
import torch
from mujoco import rollout

from star.paths import models_dir

__all__ = ["ROBOT_NAMES", "ROBOT_VARIANTS", "Robot", "load_robot", "robot_ref"]

#: The arms written by this project, models/<name>.xml.
ROBOT_NAMES: tuple[str, ...] = ("panda", "drv90l", "ur5e")
#: Shipped names for locked-joint variants (the paper's Fig. 3 DoF study): name ->
#: (arm, {joint: angle (rad)}). J6 turns the DRV90L's flange about its own axis, so locking
#: it leaves the reachable positions unchanged; J4 is the forearm roll.
ROBOT_VARIANTS: dict[str, tuple[str, dict[str, float]]] = {
    "drv90l-5dof": ("drv90l", {"J6": 0.0}),
    "drv90l-4dof": ("drv90l", {"J4": 0.0, "J6": 0.0}),
}

_EE_SITE = "ee"
_ArrayT = TypeVar("_ArrayT", np.ndarray, torch.Tensor)


# --------------------------------------------------------------------------- chain


def _rot_z_to(axis: np.ndarray) -> np.ndarray:
    """A rotation matrix A with A @ e_z = axis (axis a unit vector)."""
    z = np.array([0.0, 0.0, 1.0])
    cross = np.cross(z, axis)
    s = float(np.linalg.norm(cross))
    c = float(np.dot(z, axis))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = cross / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class _Chain:
    """The serial chain world -> ee site, as constant transforms between z-hinges.

    ee = F_0 Rz(q_0) F_1 Rz(q_1) ... F_{n-1} Rz(q_{n-1}) tip, with the rigid transform
    F_k = (rot[k], trans[k]) (float64, metres) placing joint k's frame, whose z axis is
    the hinge axis, in the frame after joint k-1 (the world for k = 0).
    """

    joint_ids: tuple[int, ...]
    rot: np.ndarray  # (n, 3, 3)
    trans: np.ndarray  # (n, 3)
    tip: np.ndarray  # (3,)
    _cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_model(cls, model: mujoco.MjModel, site_name: str) -> _Chain:
        site_id = model.site(site_name).id
        bodies: list[int] = []
        b = int(model.site_bodyid[site_id])
        while b != 0:
            bodies.append(b)
            b = int(model.body_parentid[b])
        bodies.reverse()

        rot = np.eye(3)
        trans = np.zeros(3)
        rots: list[np.ndarray] = []
        transs: list[np.ndarray] = []
        joint_ids: list[int] = []
        for b in bodies:
            if model.body_mocapid[b] != -1:
                raise ValueError(f"body {model.body(b).name!r} on the ee chain is a mocap body")
            body_rot = np.empty(9)
            mujoco.mju_quat2Mat(body_rot, model.body_quat[b])
            trans = trans + rot @ model.body_pos[b]
            rot = rot @ body_rot.reshape(3, 3)
            adr, num = int(model.body_jntadr[b]), int(model.body_jntnum[b])
            for j in range(adr, adr + num):
                jtype = mujoco.mjtJoint(int(model.jnt_type[j]))
                if jtype != mujoco.mjtJoint.mjJNT_HINGE:
                    raise ValueError(
                        f"joint {model.joint(j).name!r} is {jtype.name}; star.kinematics.robots FK "
                        "supports hinge joints only"
                    )
                pos = np.array(model.jnt_pos[j], dtype=np.float64)
                axis = np.array(model.jnt_axis[j], dtype=np.float64)
                axis /= np.linalg.norm(axis)
                align = _rot_z_to(axis)
                # MuJoCo: the body frame is rotated about `axis` through the anchor `pos`
                # by (qpos - qpos0):  Trans(pos) A Rz(q) Rz(-q0) A^T Trans(-pos).
                trans = trans + rot @ pos
                rot = rot @ align
                rots.append(rot)
                transs.append(trans)
                joint_ids.append(j)
                q0 = float(model.qpos0[model.jnt_qposadr[j]])
                rot = _rot_z(-q0) @ align.T
                trans = rot @ (-pos)
        tip = trans + rot @ model.site_pos[site_id]

        on_chain = set(joint_ids)
        off_chain = [model.joint(j).name for j in range(model.njnt) if j not in on_chain]
        if off_chain:
            raise ValueError(
                f"joints {off_chain} are not on the chain from the world to site "
                f"{site_name!r}; star.kinematics.robots models serial arms only"
            )
        if not joint_ids:
            raise ValueError(f"no joints between the world and site {site_name!r}")
        return cls(
            joint_ids=tuple(joint_ids),
            rot=np.stack(rots),
            trans=np.stack(transs),
            tip=np.asarray(tip, dtype=np.float64),
        )

    def constants(
        self, dtype: torch.dtype, device: torch.device
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(rot (n,3,3), trans (n,3,1), A, B, C (3,1)) in the given dtype/device.

        A, B, C fold the last joint with the constant tip: F_{n-1} Rz(q) tip =
        A cos q + B sin q + C.
        """
        key = (dtype, device)
        hit = self._cache.get(key)
        if hit is None:
            r_last, t_last = self.rot[-1], self.trans[-1]
            x0, y0, z0 = self.tip
            a = r_last @ np.array([x0, y0, 0.0])
            b = r_last @ np.array([-y0, x0, 0.0])
            c = r_last @ np.array([0.0, 0.0, z0]) + t_last
            # Built outside inference mode even when called inside it: inference
            # tensors cached here would break later autograd calls.
            with torch.inference_mode(False):
                hit = tuple(
                    torch.tensor(v, dtype=dtype, device=device)
                    for v in (
                        self.rot,
                        self.trans[:, :, None],
                        a[:, None],
                        b[:, None],
                        c[:, None],
                    )
                )
            self._cache[key] = hit
        return hit

    def fk(self, q_t: torch.Tensor) -> torch.Tensor:
        """q_t: (dof, N) joint angles (rad) -> (3, N) ee positions (m)."""
        rot, trans, a, b, c = self.constants(q_t.dtype, q_t.device)
        cos = torch.cos(q_t)
        sin = torch.sin(q_t)
        n = q_t.shape[0]
        p = a * cos[n - 1] + b * sin[n - 1] + c
        for k in range(n - 2, -1, -1):
            x, y, z = p[0], p[1], p[2]
            ck, sk = cos[k], sin[k]
            u = ck * x - sk * y
            v = sk * x + ck * y
            p = torch.addmm(trans[k], rot[k], torch.stack((u, v, z)))
        return p


# --------------------------------------------------------------------------- robot


def _position_actuators(model: mujoco.MjModel, joint_ids: tuple[int, ...]) -> np.ndarray:
    """Index of the one position actuator driving each chain joint."""
    by_joint: dict[int, list[int]] = {}
    for i in range(model.nu):
        if model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            continue
        kp = float(model.actuator_gainprm[i, 0])
        is_position = (
            model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED
            and model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_AFFINE
            and kp > 0
            and math.isclose(float(model.actuator_biasprm[i, 1]), -kp)
        )
        if is_position:
            by_joint.setdefault(int(model.actuator_trnid[i, 0]), []).append(i)
    out = []
    for j in joint_ids:
        acts = by_joint.get(j, [])
        if len(acts) != 1:
            raise ValueError(
                f"joint {model.joint(j).name!r} needs exactly one position actuator, "
                f"found {len(acts)}"
            )
        out.append(acts[0])
    return np.asarray(out, dtype=np.intp)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial arm: compiled MuJoCo model, joint limits (rad), batched FK (m), PD servo.

    Joint vectors ``q`` are ordered root to tip (``joint_names``), in radians.
    Build with :func:`load_robot`, not directly. ``ref`` is the string ``load_robot``
    rebuilds this robot from (file or name, ee, locked joints, floor); ``floor_z`` (m, or
    None) is the plane targets must not lie below; ``notes`` say what loading assumed
    (default ranges, held joints, an added servo), for a command to print.
    """

    name: str
    model: mujoco.MjModel
    model_path: Path
    model_sha256: str
    ee_site: str
    joint_names: tuple[str, ...]
    _joint_limits: tuple[np.ndarray, np.ndarray] = field(repr=False)
    q_home: np.ndarray
    _chain: _Chain = field(repr=False)
    _qpos_adr: np.ndarray = field(repr=False)
    _ctrl_idx: np.ndarray = field(repr=False)
    _site_id: int = field(repr=False)
    ref: str = ""
    ee_name: str = ""  # the site or body the end effector is, as the model file names it
    floor_z: float | None = None
    notes: tuple[str, ...] = ()
    _limits_t: dict = field(default_factory=dict, repr=False)

    @property
    def dof(self) -> int:
        """Number of arm joints."""
        return len(self.joint_names)

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) joint limits (rad), fresh writable copies: a robot is shared (load_robot
        caches it), so its own arrays stay read-only, and torch.as_tensor takes these
        without a warning."""
        lo, hi = self._joint_limits
        return lo.copy(), hi.copy()

    # ------------------------------------------------------------------ checks

    def _check_q(
        self, q: np.ndarray | torch.Tensor, what: str = "q", *, finite_checked: bool = False
    ) -> None:
        shape = tuple(q.shape)
        if len(shape) not in (1, 2):
            raise ValueError(
                f"{what} must have shape (N, {self.dof}) or ({self.dof},) for {self.name}, "
                f"got shape {shape}"
            )
        if shape[-1] != self.dof:
            raise ValueError(
                f"{what} has {shape[-1]} joint values per configuration but {self.name} "
                f"has dof = {self.dof} (shape {shape})"
            )
        if not finite_checked:
            self._check_finite(q, what)

    @staticmethod
    def _check_finite(q: np.ndarray | torch.Tensor, what: str = "q") -> None:
        finite = torch.isfinite(q).all() if isinstance(q, torch.Tensor) else np.isfinite(q).all()
        if not bool(finite):
            raise ValueError(f"{what} contains NaN or inf")

    @staticmethod
    def _as_float64(q: object, what: str = "q") -> np.ndarray:
        arr = np.asarray(q)
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise TypeError(f"{what} must be real numbers, got dtype {arr.dtype}")
        return np.ascontiguousarray(arr, dtype=np.float64)

    # ------------------------------------------------------------------ kinematics

    @overload
    def fk(self, q: torch.Tensor) -> torch.Tensor: ...
    @overload
    def fk(self, q: np.ndarray) -> np.ndarray: ...

    def fk(self, q: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        """Position (m) of the ee site in the world frame for joint angles q (rad).

        q: (N, dof) or (dof,) -> (N, 3) or (3,). NumPy (or anything array-like) in gives
        float64 NumPy out. A floating torch tensor in gives a tensor of the same dtype and
        device out, differentiable through autograd. Raises ValueError on a wrong shape,
        a wrong number of joints, or NaN / inf; TypeError on a non-float tensor.
        """
        # Finiteness is checked on the (N, 3) result, which is cheaper than on q: the
        # chain is bounded for finite q, and NaN / inf in any q_k reaches every output
        # coordinate (cos/sin(inf) = NaN, NaN * 0 = NaN). One sum() reduces it to a scalar.
        if isinstance(q, torch.Tensor):
            if not q.is_floating_point():
                raise TypeError(f"q must be a floating-point tensor, got {q.dtype}")
            self._check_q(q, finite_checked=True)
            single = q.dim() == 1
            q2 = q.unsqueeze(0) if single else q
            p = self._chain.fk(q2.T.contiguous())
            if not bool(torch.isfinite(p.detach().sum())):
                self._check_finite(q)
            p = p.T.contiguous()
            return p[0] if single else p
        arr = self._as_float64(q)
        self._check_q(arr, finite_checked=True)
        single = arr.ndim == 1
        rows = arr[None, :] if single else arr
        q_t = np.ascontiguousarray(rows.T)
        if not q_t.flags.writeable:
            q_t = q_t.copy()
        with torch.no_grad():
            pos = self._chain.fk(torch.from_numpy(q_t)).numpy()
        if not np.isfinite(pos.sum()):
            self._check_finite(arr)
        pos = np.ascontiguousarray(pos.T)
        return pos[0] if single else pos

    # ------------------------------------------------------------------ joint space

    def sample_q(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, dof) float64 joint angles (rad) drawn uniformly inside the joint limits."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        lo, hi = self._joint_limits
        return lo + (hi - lo) * rng.random((int(n), self.dof))

    def sample_reachable(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n targets (m, (n, 3)) reached by joint angles (rad, (n, dof)) drawn uniformly
        inside the limits, keeping only targets at or above ``floor_z`` (the whole task
        space, as Fig. 3 and whole-space evaluations draw it)."""
        if self.floor_z is None:
            q = self.sample_q(n, rng)
            return self.fk(q), q
        xs, qs, have, tried, top = [], [], 0, 0, -math.inf
        while have < n:
            q = self.sample_q(max(4096, 2 * (n - have)), rng)
            x = self.fk(q)
            keep = x[:, 2] >= self.floor_z
            xs.append(x[keep])
            qs.append(q[keep])
            have, tried, top = have + int(keep.sum()), tried + len(q), max(top, x[:, 2].max())
            if have < 1e-3 * tried:  # one target in a thousand: the floor is (nearly) above
                raise ValueError(
                    f"{self.name}: the floor at z = {self.floor_z:.4g} m is above almost all "
                    f"the arm reaches (highest sampled z {top:.4f} m); lower --floor"
                )
        if n == 0:
            return np.zeros((0, 3)), np.zeros((0, self.dof))
        return np.concatenate(xs)[:n], np.concatenate(qs)[:n]

    def clip_q(self, q: _ArrayT) -> _ArrayT:
        """q (rad, (..., dof)) clipped into the joint limits; NumPy -> float64 NumPy,
        torch -> torch (same dtype/device; gradient passes where q is inside)."""
        lo, hi = self._joint_limits
        if isinstance(q, torch.Tensor):
            if q.shape[-1:] != (self.dof,):
                raise ValueError(f"q must end in dof = {self.dof}, got shape {tuple(q.shape)}")
            key = (q.dtype, q.device)
            lim = self._limits_t.get(key)
            if lim is None:
                with torch.inference_mode(False):
                    lim = (
                        torch.tensor(lo, dtype=q.dtype, device=q.device),
                        torch.tensor(hi, dtype=q.dtype, device=q.device),
                    )
                self._limits_t[key] = lim
            return torch.clamp(q, lim[0], lim[1])
        arr = self._as_float64(q)
        if arr.shape[-1:] != (self.dof,):
            raise ValueError(f"q must end in dof = {self.dof}, got shape {arr.shape}")
        return np.clip(arr, lo, hi)

    # ------------------------------------------------------------------ physics

    def new_data(
        self, q: np.ndarray | None = None, reuse: mujoco.MjData | None = None
    ) -> mujoco.MjData:
        """A fresh MjData at rest at joint angles q (rad; default ``q_home``).

        qpos = q, qvel = 0, the servo targets (ctrl) = q clipped to the limits, and
        mj_forward has run, so ``ee_pos`` is valid at once. reuse: an MjData of this
        model to reset (mj_resetData) and return instead of allocating one (a tenth of
        a 3 ms physics task); it then simulates as a new one would.
        """
        qq = self.q_home if q is None else self._as_float64(q)
        self._check_q(qq)
        if qq.ndim != 1:
            raise ValueError(f"q must have shape ({self.dof},), got {qq.shape}")
        if reuse is None:
            data = mujoco.MjData(self.model)
        else:
            data = reuse
            mujoco.mj_resetData(self.model, data)
        data.qpos[self._qpos_adr] = qq
        data.ctrl[self._ctrl_idx] = self.clip_q(qq)
        mujoco.mj_forward(self.model, data)
        return data

    def joint_angles(self, data: mujoco.MjData) -> np.ndarray:
        """(dof,) float64 joint angles (rad, root to tip) of the arm in data: its qpos at
        the arm joints' addresses (a copy; the model may hold other joints too)."""
        return np.asarray(data.qpos[self._qpos_adr], dtype=np.float64)

    def ee_pos(self, data: mujoco.MjData) -> np.ndarray:
        """(3,) world position (m) of the ee site for data's current qpos.

        Runs mj_kinematics first (mj_step leaves site_xpos at the pre-step qpos).
        """
        mujoco.mj_kinematics(self.model, data)
        return data.site_xpos[self._site_id].copy()

    def command(self, data: mujoco.MjData, q_target: np.ndarray) -> None:
        """Set the PD position servo's targets to q_target (rad, clipped to the limits);
        the arm moves there as mj_step advances `data`."""
        qt = self._as_float64(q_target, "q_target")
        self._check_q(qt, "q_target")
        data.ctrl[self._ctrl_idx] = self.clip_q(qt)

    def settle(
        self,
        data: mujoco.MjData,
        q_target: np.ndarray,
        *,
        max_seconds: float = 3.0,
        qvel_tol: float = 1e-4,
        hold_seconds: float = 0.01,
    ) -> float:
        """Drive the PD position servo to q_target (rad) in MuJoCo physics until still.

        Sets the position actuators' ctrl to q_target (clipped to the joint limits, as
        the servo's ctrlrange would) and calls mj_step until every |qvel| < qvel_tol
        (rad/s) has held for ``hold_seconds`` (so a velocity zero crossing of an
        oscillation does not count as still). Returns the simulated seconds stepped,
        hold window included, or ``math.inf`` if the arm was not still after
        ``max_seconds`` (data is left where the stepping stopped). Ends with mj_forward,
        so data's derived quantities (site_xpos, ...) match its final qpos.

        The steps run in chunks of SETTLE_CHUNK through mujoco.rollout, on `data`
        itself: the same mj_step calls, bit for bit (tests/test_robots.py pins it to a
        step-by-step loop), without a Python round trip and a velocity check per step.
        """
        max_steps, hold_steps = self._command_settle(data, q_target, max_seconds,
                                                     qvel_tol, hold_seconds)  # fmt: skip
        model, dt = self.model, float(self.model.opt.timestep)
        stepped = _Chunks(model, data)
        still, done, result = 0, 0, math.inf
        while done < max_steps:
            n = min(SETTLE_CHUNK, max_steps - done)
            qvel = stepped.run(n)
            if qvel is None:
                # MuJoCo warned (say, the model diverged and mj_step reset the data):
                # rollout stops there, mj_step goes on, so step this settle one by one
                stepped.restore()
                limits = {"max_seconds": max_seconds, "hold_seconds": hold_seconds}
                return self.settle_by_steps(data, q_target, qvel_tol=qvel_tol, **limits)
            fast = ~(np.abs(qvel).max(axis=1) < qvel_tol)  # NaN (diverged): not still
            # still-run length at each step: steps since the last fast one, or, if none
            # in this chunk, those plus the run the previous chunk ended with
            idx = np.arange(n)
            last_fast = np.maximum.accumulate(np.where(fast, idx, -1))
            run = np.where(last_fast < 0, idx + 1 + still, idx - last_fast)
            hit = np.flatnonzero(run >= hold_steps)
            if len(hit):
                stepped.redo(int(hit[0]) + 1)  # back to the step the hold was met
                result = (done + int(hit[0]) + 1) * dt
                break
            still, done = int(run[-1]), done + n
        stepped.keep_warnings()
        mujoco.mj_forward(model, data)
        return result

    def settle_by_steps(
        self,
        data: mujoco.MjData,
        q_target: np.ndarray,
        *,
        max_seconds: float = 3.0,
        qvel_tol: float = 1e-4,
        hold_seconds: float = 0.01,
    ) -> float:
        """settle as one mj_step and one velocity check per Python call: the reference
        the chunked settle is pinned to (tests) and measured against (bench/servo_settle.py)."""
        max_steps, hold_steps = self._command_settle(data, q_target, max_seconds,
                                                     qvel_tol, hold_seconds)  # fmt: skip
        model, dt = self.model, float(self.model.opt.timestep)
        still, result = 0, math.inf
        for step in range(1, max_steps + 1):
            mujoco.mj_step(model, data)
            still = still + 1 if np.abs(data.qvel).max() < qvel_tol else 0
            if still >= hold_steps:
                result = step * dt
                break
        mujoco.mj_forward(model, data)
        return result

    def _command_settle(
        self,
        data: mujoco.MjData,
        q_target: np.ndarray,
        max_seconds: float,
        qvel_tol: float,
        hold_seconds: float,
    ) -> tuple[int, int]:
        """Check a settle's arguments and set the servo targets; (max steps, hold steps)."""
        qt = self._as_float64(q_target, "q_target")
        self._check_q(qt, "q_target")
        if qt.ndim != 1:
            raise ValueError(f"q_target must have shape ({self.dof},), got {qt.shape}")
        if not (max_seconds > 0 and qvel_tol > 0 and hold_seconds >= 0):
            raise ValueError("max_seconds and qvel_tol must be > 0, hold_seconds >= 0")
        data.ctrl[self._ctrl_idx] = self.clip_q(qt)
        dt = float(self.model.opt.timestep)
        return math.ceil(max_seconds / dt - 1e-9), max(1, math.ceil(hold_seconds / dt - 1e-9))


#: physics steps per mujoco.rollout call in Robot.settle: long enough that the call's
#: overhead (about 5 us) is small against 64 steps (about 200 us), short enough that
#: the steps redone after a hold is met mid-chunk (32 on average) stay few
SETTLE_CHUNK = 64
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


class _Chunks:
    """data stepped n steps at a time by mujoco.rollout with its ctrl held; the last
    chunk can be redone to an earlier step (from the state and warm start it began at).

    rollout zeroes data's warning counts at each call and stops at a warning, where
    mj_step goes on: the counts are kept aside (restore, keep_warnings), and run reports
    a chunk that warned."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.model, self.data = model, data
        nstate = mujoco.mj_stateSize(model, _FULL)
        self.start, self.warm = np.empty((1, nstate)), np.empty((1, model.nv))
        self.states = np.empty((1, SETTLE_CHUNK, nstate))
        self.ctrl = np.ascontiguousarray(np.broadcast_to(data.ctrl, (1, SETTLE_CHUNK, model.nu)))
        self._qvel = slice(1 + model.nq, 1 + model.nq + model.nv)  # FULLPHYSICS: time, qpos, qvel
        self.first = np.empty(nstate)
        mujoco.mj_getState(model, data, self.first, _FULL)
        self.first_warm = data.qacc_warmstart.copy()
        self.warnings = (data.warning.number.copy(), data.warning.lastinfo.copy())
        self.last = 0

    def run(self, n: int) -> np.ndarray | None:
        """Step n (<= SETTLE_CHUNK) times; (n, nv) qvel after each step (a view), or
        None if MuJoCo warned in them."""
        mujoco.mj_getState(self.model, self.data, self.start[0], _FULL)
        self.warm[0] = self.data.qacc_warmstart
        self._rollout(n)
        if self.data.warning.number.any():
            return None
        return self.states[0, :n, self._qvel]

    def redo(self, n: int) -> None:
        """Leave data n steps after the last run's start (no-op if that is where it is)."""
        if n < self.last:
            self._rollout(n)

    def restore(self) -> None:
        """data as it was when the settle began: state, warm start, warning counts."""
        mujoco.mj_setState(self.model, self.data, self.first, _FULL)
        self.data.qacc_warmstart[:] = self.first_warm
        self.keep_warnings()

    def keep_warnings(self) -> None:
        """data's warning counts as they were before the first chunk."""
        self.data.warning.number[:], self.data.warning.lastinfo[:] = self.warnings

    def _rollout(self, n: int) -> None:
        rollout.rollout(
            [self.model], [self.data], self.start, self.ctrl[:, :n], nstep=n,
            initial_warmstart=self.warm, state=self.states[:, :n], skip_checks=True,
        )  # fmt: skip
        self.last = n


# --------------------------------------------------------------------------- loading

_CACHE: dict[str, Robot] = {}


def robot_ref(
    source: str,
    ee: str | None = None,
    lock: dict[str, float] | None = None,
    floor: float | None = None,
) -> str:
    """The canonical reference string of a robot: ``SOURCE[?ee=NAME&lock=J:A,..&floor=Z]``
    (angles in rad, floor in m). ``load_robot(ref)`` rebuilds the same robot."""
    opts = []
    if ee:
        opts.append(f"ee={ee}")
    if lock:
        opts.append("lock=" + ",".join(f"{j}:{float(a)!r}" for j, a in sorted(lock.items())))
    if floor is not None:
        opts.append(f"floor={float(floor)!r}")
    return source + ("?" + "&".join(opts) if opts else "")


def parse_ref(ref: str) -> tuple[str, str | None, dict[str, float], float | None]:
    """(source, ee, lock, floor) of a robot reference (robot_ref's inverse)."""
    if not isinstance(ref, str) or not ref:
        raise ValueError(f"robot must be a name or a file path, got {ref!r}")
    if "?" in ref and Path(ref).expanduser().exists():  # a file whose name has a "?"
        return ref, None, {}, None
    source, _, query = ref.rpartition("?") if "?" in ref else (ref, "", "")
    ee, lock, floor = None, {}, None
    seen: set[str] = set()
    for opt in filter(None, query.split("&")):
        key, _, val = opt.partition("=")
        if key in seen:
            raise ValueError(f"robot {ref!r}: option {key!r} is given twice")
        seen.add(key)
        try:
            if key == "ee" and val:
                ee = val
            elif key == "lock":
                items = [item.rpartition(":") for item in filter(None, val.split(","))]
                lock = {j: float(a) for j, _, a in items}
            elif key == "floor":
                floor = float(val)
            else:
                raise ValueError(key)
        except ValueError:
            raise ValueError(
                f"robot {ref!r}: cannot read option {opt!r} (ee=NAME, lock=JOINT:RAD,..., floor=Z)"
            ) from None
        if key == "lock" and len(lock) < len(items):
            raise ValueError(f"robot {ref!r}: a joint is locked twice in {opt!r}")
    return source, ee, lock, floor


def _finish(
    model: mujoco.MjModel,
    *,
    name: str,
    ref: str,
    path: Path,
    sha: str,
    site: str,
    floor: float | None,
    notes: tuple[str, ...] = (),
    ee_name: str = "",
) -> Robot:
    """The Robot of a compiled model whose every joint is an arm joint on the chain from
    the world to `site`, each driven by one position actuator."""
    chain = _Chain.from_model(model, site)
    jids = chain.joint_ids
    if not all(model.jnt_limited[j] for j in jids):
        raise ValueError(f"{path}: every arm joint must be limited")
    lo = _readonly(model.jnt_range[list(jids), 0])
    hi = _readonly(model.jnt_range[list(jids), 1])
    qpos_adr = np.asarray([model.jnt_qposadr[j] for j in jids], dtype=np.intp)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    home = model.key_qpos[key][qpos_adr] if key >= 0 else np.clip(model.qpos0[qpos_adr], lo, hi)
    return Robot(
        name=name,
        model=model,
        model_path=path,
        model_sha256=sha,
        ee_site=site,
        joint_names=tuple(model.joint(j).name for j in jids),
        _joint_limits=(lo, hi),
        q_home=_readonly(np.clip(home, lo, hi)),
        _chain=chain,
        _qpos_adr=qpos_adr,
        _ctrl_idx=_position_actuators(model, jids),
        _site_id=int(model.site(site).id),
        ref=ref,
        ee_name=ee_name or f"site {site}",
        floor_z=None if floor is None else float(floor),
        notes=notes,
    )


def _check_options(ee: str | None, lock: dict[str, float], floor: float | None) -> None:
    """ValueError unless ee is a non-empty name, every lock angle finite radians and the
    floor a finite height (m)."""
    if ee is not None and not (isinstance(ee, str) and ee):
        raise ValueError(f"the end effector must be a site, body or link name, got {ee!r}")
    for j, a in lock.items():
        real = isinstance(a, (int, float, np.integer, np.floating)) and not isinstance(a, bool)
        if not (isinstance(j, str) and j and real and math.isfinite(a)):
            raise ValueError(f"lock angles must be finite radians by joint name, got {j!r}: {a!r}")
    real = isinstance(floor, (int, float, np.integer, np.floating)) and not isinstance(floor, bool)
    if floor is not None and not (real and math.isfinite(floor)):
        raise ValueError(f"floor must be a finite height in metres, got {floor!r}")


def _check_moves(robot: Robot) -> None:
    """ValueError when the end effector does not move with the joints: such a chain has no
    task space to split (a zero-length arm, or one whose joints all turn about the ee)."""
    xyz = robot.fk(robot.sample_q(256, np.random.default_rng(0)))
    if float(np.ptp(xyz, axis=0).max()) < 1e-3:
        raise ValueError(
            f"{robot.name}: the end effector does not move with the joints (its task space "
            f"is a point at {xyz[0].round(4).tolist()} m); name another one with --ee"
        )


def _build(ref: str) -> Robot:
    source, ee, lock, floor = parse_ref(ref)
    _check_options(ee, lock, floor)
    if source in ROBOT_VARIANTS:
        if lock:
            raise ValueError(
                f"{source} already locks {ROBOT_VARIANTS[source][1]}; lock {source}'s "
                f"arm ({ROBOT_VARIANTS[source][0]}) instead"
            )
        base, lock = ROBOT_VARIANTS[source]
        path = models_dir() / f"{base}.xml"
        name = source
    elif source in ROBOT_NAMES:
        path = models_dir() / f"{source}.xml"
        name = source
    else:
        path = Path(source).expanduser()
        if not (path.suffix.lower() in (".xml", ".urdf", ".mjcf") or path.exists()):
            known = ", ".join((*ROBOT_NAMES, *ROBOT_VARIANTS))
            raise ValueError(
                f"unknown robot {source!r}; known robots: {known}, or the path of an MJCF "
                "(.xml) or URDF (.urdf) file"
            )
        name = ""
    if source in ROBOT_NAMES and not (ee or lock):
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
        model = mujoco.MjModel.from_xml_path(str(path))
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, _EE_SITE) < 0:
            raise ValueError(f"{path} has no site named {_EE_SITE!r}")
        return _finish(model, name=name, ref=ref, path=path, sha=sha, site=_EE_SITE, floor=floor)
    from star.kinematics.arm_import import import_arm

    arm = import_arm(path, ee=ee, lock=lock)
    if not name:  # a user's file: its own model name, told apart from a shipped arm's
        name = arm.name + ("-file" if arm.name in (*ROBOT_NAMES, *ROBOT_VARIANTS) else "")
    robot = _finish(
        arm.model,
        name=name,
        ref=ref,
        path=arm.path,
        sha=arm.sha256,
        site=arm.site,
        floor=floor,
        notes=arm.notes,
        ee_name=arm.ee_name,
    )
    _check_moves(robot)
    return robot


def load_robot(
    name: str,
    ee: str | None = None,
    lock: dict[str, float] | None = None,
    floor: float | None = None,
) -> Robot:
    """A robot, compiled once and cached.

    `name` is a shipped arm (``ROBOT_NAMES``), a locked variant (``ROBOT_VARIANTS``), the
    path of an MJCF or URDF file, or a reference string (``Robot.ref``) that carries the
    options. `ee`: the site, body or URDF link whose origin is the end effector (default:
    the "ee" site of a shipped arm, else the last body of the chain). `lock`: joints held
    at fixed angles (rad), removed from the arm. `floor` (m): targets below this height
    are outside the task space (None: the reference's floor, if it names one, else no
    floor). Options given here win over a reference's own. Raises ValueError saying what
    is wrong (an unknown name lists the known ones).
    """
    if isinstance(name, os.PathLike):
        name = os.fspath(name)
    src, ee0, lock0, floor0 = parse_ref(name)
    if lock is not None and not isinstance(lock, dict):
        raise ValueError(f"lock must be a dict of joint name -> angle (rad), got {lock!r}")
    _check_options(ee, lock or {}, floor)
    ref = robot_ref(
        src,
        ee if ee is not None else ee0,
        {**lock0, **(lock or {})},
        floor if floor is not None else floor0,
    )
    if src not in ROBOT_NAMES and src not in ROBOT_VARIANTS:
        # a file is keyed by its absolute path, so the ref means the same from any folder
        p = Path(src).expanduser()
        if p.exists():
            ref = robot_ref(str(p.resolve()), *parse_ref(ref)[1:])
    robot = _CACHE.get(ref)
    if robot is None:
        robot = _CACHE[ref] = _build(ref)
    return robot
