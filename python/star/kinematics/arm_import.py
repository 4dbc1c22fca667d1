"""Import a user's arm file (MJCF or URDF) as a STAR robot: a serial chain of hinges.

STAR needs of an arm: a fixed base, a chain of revolute joints from the world to an
end-effector point, a limit on each joint, a position servo on each joint and no
contacts (its results depend on kinematics, joint limits and the servo). A published
model has more than that: gripper fingers, tendons, visual meshes, actuators of its own
kind, keyframes. `import_arm` edits the file's MjSpec down to what STAR needs and says
what it did (``ArmImport.notes``):

- the end effector is a site, a body or a URDF link (fixed links are kept: the URDF is
  compiled with ``fusestatic`` off); without a name, the site "ee" if there is one, else
  the last body of the chain;
- joints off the chain to it (fingers) are held at their reference angle, and locked
  joints (``lock``) at the angle given: each is removed and its turn folded into its
  body's frame, so the body and all it carries stay where the joint held them;
- a chain joint with no limit gets [-pi, pi];
- the file's actuators, tendons, equality constraints and sensors give way to one
  position servo per joint, critically damped at 20 rad/s for the largest inertia the
  joint sees over sampled poses, with gravity compensation on every body;
- mesh files that are not on disk are dropped with their geoms (visual meshes are
  never needed for kinematics); the bodies keep their declared inertia.

Errors (ValueError) say why a file cannot be an arm: free or ball joints, a prismatic
joint on the chain, no revolute joint, an end effector that is not there.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["ArmImport", "import_arm", "EE_SITE"]

#: The site import_arm adds at the end effector.
EE_SITE = "star_ee"
#: The servo's natural frequency (rad/s) and damping ratio at a joint's largest inertia.
SERVO_OMEGA = 20.0
SERVO_ZETA = 1.0
_MAX_FILE_BYTES = 64 << 20


@dataclass(frozen=True)
class ArmImport:
    """A compiled arm model ready for star.kinematics.robots, and what import assumed."""

    model: mujoco.MjModel
    path: Path
    sha256: str
    site: str
    ee_name: str  # the site or body (URDF link) the end effector is, as the file names it
    name: str  # the file's model name (URDF robot, MJCF model), else the file's stem
    notes: tuple[str, ...]


def _read_spec(path: Path) -> tuple[mujoco.MjSpec, bytes]:
    if not path.is_file():
        what = "does not exist" if not path.exists() else "is not a regular file"
        raise ValueError(f"robot file {path} {what}")
    if path.stat().st_size > _MAX_FILE_BYTES:
        raise ValueError(f"robot file {path} is over {_MAX_FILE_BYTES >> 20} MiB")
    if path.suffix not in (".urdf", ".xml", ".mjcf"):  # MuJoCo picks its parser by it
        raise ValueError(
            f"robot file {path}: name it with a lower-case .xml (MJCF) or .urdf suffix"
        )
    data = path.read_bytes()
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError / mujoco.FatalError on a bad file
        raise ValueError(f"robot file {path} cannot be read by MuJoCo: {_one_line(exc)}") from None
    spec.compiler.fusestatic = False  # keep fixed URDF links (a tool flange) addressable
    spec.compiler.boundmass = 1e-3  # a body whose only geoms were missing meshes
    spec.compiler.boundinertia = 1e-6
    # import_arm finds spec elements by the compiled model's names: name the unnamed ones
    for kind, prefix in (("bodies", "star_body"), ("joints", "star_joint")):
        for k, item in enumerate(getattr(spec, kind)):
            if not item.name:
                item.name = f"{prefix}_{k}"
    return spec, data


def _one_line(exc: BaseException) -> str:
    """MuJoCo's message (often several lines) as one line."""
    return " ".join(str(exc).split())


def _drop_missing_meshes(spec: mujoco.MjSpec, path: Path, notes: list[str]) -> None:
    """Remove mesh assets whose file is not on disk, with the geoms that use them."""
    base = Path(spec.modelfiledir or path.parent)
    meshdir = base / (spec.compiler.meshdir or spec.meshdir or "")
    missing = {}
    for mesh in list(spec.meshes):
        if not mesh.file:
            continue
        name = Path(mesh.file).name if spec.strippath else mesh.file
        cands = [meshdir / name, base / mesh.file, Path(mesh.file)]
        if not any(c.is_file() for c in cands):
            missing[mesh.name] = mesh.file
    if not missing:
        return
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH and geom.meshname in missing:
            spec.delete(geom)
    for mesh in list(spec.meshes):
        if mesh.name in missing:
            spec.delete(mesh)
    first = sorted(missing.values())[0]
    notes.append(
        f"{len(missing)} mesh file(s) the model uses are not on disk (e.g. {first!r}, looked "
        f"for in {meshdir}): their geoms are left out (meshes are not needed for "
        "kinematics; declared inertias are kept)"
    )


def _compile(spec: mujoco.MjSpec, path: Path) -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as exc:
        msg = _one_line(exc)
        hint = ""
        if "file" in msg.lower() or "resource" in msg.lower():
            hint = " (a file the model names is missing: restore it, or remove its reference)"
        raise ValueError(f"robot file {path} does not compile in MuJoCo: {msg}{hint}") from None


def _chain_bodies(model: mujoco.MjModel, body: int) -> list[int]:
    out = []
    while body != 0:
        out.append(body)
        body = int(model.body_parentid[body])
    return out[::-1]


def _hinges_on_path(model: mujoco.MjModel, body: int) -> tuple[int, int]:
    """(hinge joints, other joints) between the world and body."""
    hinge = other = 0
    for b in _chain_bodies(model, body):
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                hinge += 1
            else:
                other += 1
    return hinge, other


def _find_ee(
    model: mujoco.MjModel, ee: str | None, notes: list[str]
) -> tuple[int, np.ndarray, str]:
    """(body id, point in that body's frame (m), its name) of the end effector."""
    if ee:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, ee)
        if sid >= 0:
            return int(model.site_bodyid[sid]), np.array(model.site_pos[sid]), f"site {ee}"
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ee)
        if bid >= 0:
            return bid, np.zeros(3), f"body {ee}"
        sites = [model.site(i).name for i in range(model.nsite)]
        bodies = [model.body(i).name for i in range(1, model.nbody)]
        raise ValueError(
            f"--ee {ee!r} is neither a site nor a body (URDF link) of the file; sites: "
            f"{sites[:12]}, bodies: {bodies[:20]}"
        )
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee")
    if sid >= 0:  # a site named "ee", as this project's own models have
        return int(model.site_bodyid[sid]), np.array(model.site_pos[sid]), "site ee"

    if model.nbody < 2:
        raise ValueError("the file has no body besides the world: it holds no arm")

    # The last body of the chain: the most hinges between it and the world, then the
    # fewest other joints (a hand, not its fingers), then the deepest.
    def rank(b: int) -> tuple[int, int, int, int]:
        hinges, others = _hinges_on_path(model, b)
        return hinges, -others, len(_chain_bodies(model, b)), -b

    best = max(range(1, model.nbody), key=rank)
    notes.append(
        f"no --ee given: the end effector is the origin of body {model.body(best).name!r}, "
        "the last body of the chain"
    )
    return best, np.zeros(3), f"body {model.body(best).name}"


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _fold_joint(spec_body: mujoco.MjsBody, model: mujoco.MjModel, j: int, angle: float) -> None:
    """Fold hinge or slide joint j, held at `angle` (rad or m), into its body's frame."""
    b = int(model.jnt_bodyid[j])
    pos, quat = np.array(model.body_pos[b]), np.array(model.body_quat[b])
    flat = np.empty(9)
    mujoco.mju_quat2Mat(flat, quat)
    rot = flat.reshape(3, 3)
    axis = np.array(model.jnt_axis[j])
    turn = angle - float(model.qpos0[model.jnt_qposadr[j]])
    if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
        pos = pos + rot @ (axis * turn)
    else:
        dq = np.empty(4)
        mujoco.mju_axisAngle2Quat(dq, axis, turn)
        r = np.empty(9)
        mujoco.mju_quat2Mat(r, dq)
        anchor = np.array(model.jnt_pos[j])
        pos = pos + rot @ (anchor - r.reshape(3, 3) @ anchor)
        quat = _quat_mul(quat, dq)
    spec_body.pos = pos
    spec_body.quat = quat
    spec_body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT


def _check_joint_types(model: mujoco.MjModel, chain_joints: list[int], path: Path) -> None:
    for j in range(model.njnt):
        jt = mujoco.mjtJoint(int(model.jnt_type[j]))
        name = model.joint(j).name or f"#{j}"
        if jt == mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(
                f"{path}: joint {name!r} is a free joint (a floating base or a loose object); "
                "STAR models fixed-base serial arms: remove it or fix the body to the world"
            )
        if jt == mujoco.mjtJoint.mjJNT_BALL:
            raise ValueError(f"{path}: joint {name!r} is a ball joint; STAR arms have hinges only")
        if j in chain_joints and jt == mujoco.mjtJoint.mjJNT_SLIDE:
            raise ValueError(
                f"{path}: joint {name!r} on the chain to the end effector is prismatic; "
                "STAR's FK supports revolute joints only (lock it with --lock)"
            )


def _full_inertia(model: mujoco.MjModel, data: mujoco.MjData, out: np.ndarray) -> None:
    """The dense joint-space inertia into out (nv, nv): MuJoCo 4 takes (m, d, dst),
    MuJoCo 3 (m, dst, d.qM)."""
    if hasattr(data, "qM"):
        mujoco.mj_fullM(model, out, data.qM)
    else:
        mujoco.mj_fullM(model, data, out)


def _servo_gains(model: mujoco.MjModel, dofs: list[int]) -> np.ndarray:
    """(n, 2) kp (N m/rad), kv (N m s/rad): critically damped at SERVO_OMEGA for the
    largest joint-space inertia (armature included) over sampled poses."""
    rng = np.random.default_rng(0)
    data = mujoco.MjData(model)
    full = np.zeros((model.nv, model.nv))
    inertia = np.zeros(len(dofs))
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    for _ in range(64):
        data.qpos[:] = lo + (hi - lo) * rng.random(model.njnt)
        mujoco.mj_forward(model, data)
        _full_inertia(model, data, full)
        inertia = np.maximum(inertia, np.diag(full)[dofs])
    inertia = np.maximum(inertia, 1e-4)
    return np.stack([inertia * SERVO_OMEGA**2, 2 * SERVO_ZETA * SERVO_OMEGA * inertia], 1)


def _strip_for_servo(spec: mujoco.MjSpec, notes: list[str]) -> None:
    dropped = []
    kinds = {
        "actuators": "actuator(s)",
        "tendons": "tendon(s)",
        "equalities": "equality constraint(s) (a URDF mimic joint is one)",
        "sensors": "sensor(s)",
        "keys": "",
    }
    for kind, what in kinds.items():
        items = list(getattr(spec, kind))
        for item in items:
            spec.delete(item)
        if items and what:
            dropped.append(f"{len(items)} {what}")
    if dropped:
        notes.append(f"replaced by STAR's servo: the file's {', '.join(dropped)}")


def _held_joints(
    model: mujoco.MjModel, chain: list[int], lock: dict[str, float], path: Path, notes: list[str]
) -> dict[int, float]:
    """Joint id -> the angle (rad, or m for a slide) it is held at: every joint off the
    chain at its reference, and each locked one at its lock (checked against its range)."""
    names = {model.joint(j).name: j for j in range(model.njnt)}
    unknown = sorted(set(lock) - set(names))
    if unknown:
        raise ValueError(f"--lock: {unknown} are not joints of {path.name}; joints: {list(names)}")
    off_chain = [j for j in range(model.njnt) if j not in chain]
    held = {j: float(model.qpos0[model.jnt_qposadr[j]]) for j in off_chain}
    if held:
        notes.append(
            f"joints off the chain to the end effector are held at their reference: "
            f"{[model.joint(j).name for j in held]} (if one belongs to the arm, name the end "
            "effector with --ee)"
        )
    for n, a in lock.items():
        j = names[n]
        lo, hi = model.jnt_range[j]
        if model.jnt_limited[j] and not lo <= a <= hi:
            raise ValueError(
                f"--lock {n}={a:g}: outside the joint's range [{lo:.4g}, {hi:.4g}] rad"
            )
        held[j] = float(a)
    return held


def _add_servo(
    spec: mujoco.MjSpec, path: Path, joints: list[str], notes: list[str]
) -> mujoco.MjModel:
    """Give each arm joint STAR's position servo (gains from the compiled inertia, so the
    model is compiled twice) and return the compiled model."""
    for n in joints:
        spec.add_actuator(name=f"star_servo_{n}", target=n, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    model = _compile(spec, path)
    gains = _servo_gains(model, [int(model.jnt_dofadr[model.joint(n).id]) for n in joints])
    for n, (kp, kv) in zip(joints, gains, strict=True):
        act = spec.actuator(f"star_servo_{n}")
        act.set_to_position(kp=float(kp), kv=float(kv))
        act.inheritrange = 1.0
    notes.append(
        f"servo: one position actuator per joint, kp {gains[:, 0].min():.3g}-"
        f"{gains[:, 0].max():.3g} N m/rad, critically damped at {SERVO_OMEGA:.0f} rad/s; "
        "gravity compensated; contacts off"
    )
    return _compile(spec, path)


def import_arm(
    path: str | Path, ee: str | None = None, lock: dict[str, float] | None = None
) -> ArmImport:
    """The arm in MJCF / URDF file `path` as a compiled STAR model (see the module doc).

    ee: site, body or URDF link name; lock: {joint: angle (rad)} joints to hold.
    """
    path = Path(path).expanduser().resolve()
    spec, data = _read_spec(path)
    notes: list[str] = []
    _drop_missing_meshes(spec, path, notes)
    model = _compile(spec, path)

    ee_body, ee_point, ee_name = _find_ee(model, ee, notes)
    chain = [
        j
        for b in _chain_bodies(model, ee_body)
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b])
    ]
    _check_joint_types(model, chain, path)
    held = _held_joints(model, chain, lock or {}, path, notes)
    arm = [j for j in chain if j not in held]
    if not arm:
        raise ValueError(f"{path}: no revolute joint is left between the world and the ee")

    # Put the ee point on a site of its own, before bodies move under locked joints.
    ee_spec = spec.body(model.body(ee_body).name) if ee_body else spec.worldbody
    ee_spec.add_site(name=EE_SITE, pos=ee_point, size=[0.01, 0, 0])
    for j, angle in held.items():
        _fold_joint(spec.body(model.body(int(model.jnt_bodyid[j])).name), model, j, angle)
        spec.delete(spec.joint(model.joint(j).name))

    degree = spec.compiler.degree
    unlimited = []
    for j in arm:
        js = spec.joint(model.joint(j).name)
        if not model.jnt_limited[j]:
            js.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            js.range = [-180.0, 180.0] if degree else [-math.pi, math.pi]
            unlimited.append(model.joint(j).name)
        js.actgravcomp = True
    if unlimited:
        notes.append(f"joints with no limit get [-pi, pi] rad: {unlimited}")

    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    home = [float(model.key_qpos[key][model.jnt_qposadr[j]]) for j in arm] if key >= 0 else None
    _strip_for_servo(spec, notes)
    if home is not None:
        spec.add_key(name="home", qpos=home)
    for b in spec.bodies:
        b.gravcomp = 1.0
    for g in spec.geoms:
        g.contype, g.conaffinity = 0, 0
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = min(float(spec.option.timestep), 0.002)
    model = _add_servo(spec, path, [model.joint(j).name for j in arm], notes)
    return ArmImport(
        model=model,
        path=path,
        sha256=hashlib.sha256(data).hexdigest(),
        site=EE_SITE,
        ee_name=ee_name,
        name=spec.modelname or path.stem,
        notes=tuple(notes),
    )
