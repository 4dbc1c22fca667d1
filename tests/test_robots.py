"""star.kinematics.robots: FK against MuJoCo and independent DH code, gradients, errors, servo.

The published numbers used below (DH tables, joint limits, check poses) are typed here
from docs/sources.md independently of the MJCF files:
- Panda: Franka's modified (Craig) DH table and joint limits.
- DRV90L: the joint-origin chain of Delta's ROS-Industrial drv90l description, and the
  equivalent standard DH table given there (mm, deg).
- UR5e: Universal Robots' published standard DH table and its q = 0 flange position.
"""

from __future__ import annotations

import hashlib
import math

import mujoco
import numpy as np
import pytest
import torch

from star.kinematics.robots import ROBOT_NAMES, Robot, _Chain, load_robot

PI = math.pi
pytestmark = pytest.mark.filterwarnings("error")

# ----------------------------------------------------------------------------- reference


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tr(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def _rot_axis(axis: np.ndarray, a: float) -> np.ndarray:
    """4x4 rotation by angle a about a unit axis (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    t = np.eye(4)
    t[:3, :3] = np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * kx @ kx
    return t


# Franka Panda, modified DH: (a_{i-1} m, d_i m, alpha_{i-1} rad); last row is the flange.
PANDA_MDH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -PI / 2),
    (0.0, 0.316, PI / 2),
    (0.0825, 0.0, PI / 2),
    (-0.0825, 0.384, -PI / 2),
    (0.0, 0.0, PI / 2),
    (0.088, 0.0, PI / 2),
    (0.0, 0.107, 0.0),
]
PANDA_LIMITS = [
    (-2.8973, 2.8973),
    (-1.7628, 1.7628),
    (-2.8973, 2.8973),
    (-3.0718, -0.0698),
    (-2.8973, 2.8973),
    (-0.0175, 3.7525),
    (-2.8973, 2.8973),
]


def panda_mdh_fk(q: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    for i, (a, d, alpha) in enumerate(PANDA_MDH):
        theta = q[i] if i < 7 else 0.0
        t = t @ _rx(alpha) @ _tr(a, 0, 0) @ _rz(theta) @ _tr(0, 0, d)
    return t[:3, 3]


# Delta DRV90L, joint-origin chain (m) and axes; flange +0.010 m along x of link 6.
DRV_ORIGINS = [
    (0, 0, 0.226),
    (0.025, 0, 0.148),
    (0, 0, 0.440),
    (0.145, 0, 0.040),
    (0.290, 0, 0),
    (0.064, 0, 0),
]
DRV_AXES = [(0, 0, 1), (0, 1, 0), (0, 1, 0), (1, 0, 0), (0, 1, 0), (1, 0, 0)]
DRV_LIMITS_DEG = [(-170, 170), (-105, 135), (-205, 65), (-190, 190), (-120, 120), (-360, 360)]


def drv_chain_fk(q: np.ndarray, upto: int = 6) -> np.ndarray:
    """Flange (upto = 6) or the origin of joint `upto` + 1's frame (0-based count)."""
    t = np.eye(4)
    for i in range(upto):
        t = t @ _tr(*DRV_ORIGINS[i]) @ _rot_axis(np.array(DRV_AXES[i], float), q[i])
    if upto < 6:
        return (t @ _tr(*DRV_ORIGINS[upto]))[:3, 3]
    return (t @ _tr(0.010, 0, 0))[:3, 3]


# Delta DRV90L, standard DH (mm, deg): T_i = Rz(theta_i + off_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
DRV_SDH_A = (25, 440, 40, 0, 0, 0)
DRV_SDH_ALPHA = (-90, 0, -90, 90, -90, 0)
DRV_SDH_D = (374, 0, 0, 435, 0, 74)
DRV_SDH_OFF = (0, -90, 0, 0, 0, 0)


def drv_sdh_fk(q: np.ndarray, frames: int = 6) -> np.ndarray:
    t = np.eye(4)
    for i in range(frames):
        t = (
            t
            @ _rz(q[i] + math.radians(DRV_SDH_OFF[i]))
            @ _tr(0, 0, DRV_SDH_D[i] / 1000)
            @ _tr(DRV_SDH_A[i] / 1000, 0, 0)
            @ _rx(math.radians(DRV_SDH_ALPHA[i]))
        )
    return t[:3, 3]


# Universal Robots UR5e, standard DH: (d_i m, a_i m, alpha_i rad).
UR5E_SDH = [
    (0.1625, 0.0, PI / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.3922, 0.0),
    (0.1333, 0.0, PI / 2),
    (0.0997, 0.0, -PI / 2),
    (0.0996, 0.0, 0.0),
]


def ur5e_sdh_fk(q: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    for qi, (d, a, alpha) in zip(q, UR5E_SDH, strict=True):
        t = t @ _rz(qi) @ _tr(0, 0, d) @ _tr(a, 0, 0) @ _rx(alpha)
    return t[:3, 3]


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(params=ROBOT_NAMES)
def robot(request: pytest.FixtureRequest) -> Robot:
    return load_robot(request.param)


# ----------------------------------------------------------------------------- loading


def test_load_and_metadata(robot: Robot) -> None:
    assert load_robot(robot.name) is robot  # cached
    assert robot.dof == {"panda": 7, "drv90l": 6, "ur5e": 6}[robot.name]
    assert robot.model.nq == robot.dof == robot.model.nu
    assert robot.ee_site == "ee"
    assert len(robot.joint_names) == robot.dof
    assert robot.model_path.name == f"{robot.name}.xml"
    assert robot.model_sha256 == hashlib.sha256(robot.model_path.read_bytes()).hexdigest()
    lo, hi = robot.joint_limits
    assert lo.dtype == hi.dtype == np.float64 and lo.shape == hi.shape == (robot.dof,)
    if robot.name == "panda":
        expect = np.array(PANDA_LIMITS)
    elif robot.name == "ur5e":
        expect = np.array([(-2 * PI, 2 * PI)] * 6)
    else:
        expect = np.radians(np.array(DRV_LIMITS_DEG, dtype=float))
    np.testing.assert_allclose(lo, expect[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(hi, expect[:, 1], rtol=0, atol=1e-12)
    assert np.all(robot.model.jnt_limited)
    assert np.all((robot.q_home >= lo) & (robot.q_home <= hi))


def test_unknown_robot_lists_known_names() -> None:
    with pytest.raises(ValueError) as err:
        load_robot("ur10")
    msg = str(err.value)
    assert "ur10" in msg and "panda" in msg and "drv90l" in msg and "ur5e" in msg


def test_collisions_off(robot: Robot) -> None:
    m = robot.model
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)


# ----------------------------------------------------------------------------- FK


def test_fk_matches_mujoco(robot: Robot) -> None:
    rng = np.random.default_rng(1)
    q = robot.sample_q(1000, rng)
    p = robot.fk(q)
    assert p.shape == (1000, 3) and p.dtype == np.float64
    data = mujoco.MjData(robot.model)
    site = robot.model.site("ee").id
    ref = np.empty_like(p)
    for i, qi in enumerate(q):
        data.qpos[:] = qi
        mujoco.mj_kinematics(robot.model, data)
        ref[i] = data.site_xpos[site]
    assert np.abs(p - ref).max() < 1e-9


def test_check_poses() -> None:
    panda, drv = load_robot("panda"), load_robot("drv90l")
    np.testing.assert_allclose(panda.fk(np.zeros(7)), [0.088, 0, 0.926], atol=1e-12)
    np.testing.assert_allclose(panda_mdh_fk(np.zeros(7)), [0.088, 0, 0.926], atol=1e-12)
    np.testing.assert_allclose(drv.fk(np.zeros(6)), [0.534, 0, 0.854], atol=1e-12)
    np.testing.assert_allclose(drv_chain_fk(np.zeros(6)), [0.534, 0, 0.854], atol=1e-12)
    np.testing.assert_allclose(drv_sdh_fk(np.zeros(6)), [0.534, 0, 0.854], atol=1e-12)
    ur5e = load_robot("ur5e")  # the vendor's check value for its DH table
    np.testing.assert_allclose(ur5e.fk(np.zeros(6)), [-0.8172, -0.2329, 0.0628], atol=1e-12)
    np.testing.assert_allclose(ur5e_sdh_fk(np.zeros(6)), [-0.8172, -0.2329, 0.0628], atol=1e-12)
    # Wrist centre: origin of the J5 frame in the chain, of frame 4 in the standard DH.
    np.testing.assert_allclose(drv_chain_fk(np.zeros(6), upto=4), [0.46, 0, 0.854], atol=1e-12)
    np.testing.assert_allclose(drv_sdh_fk(np.zeros(6), frames=4), [0.46, 0, 0.854], atol=1e-12)
    data = drv.new_data(np.zeros(6))
    np.testing.assert_allclose(data.xpos[drv.model.body("link5").id], [0.46, 0, 0.854], atol=1e-12)


def test_fk_matches_independent_dh() -> None:
    rng = np.random.default_rng(2)
    panda, drv = load_robot("panda"), load_robot("drv90l")
    for q in panda.sample_q(20, rng):
        np.testing.assert_allclose(panda.fk(q), panda_mdh_fk(q), rtol=0, atol=1e-12)
    for q in drv.sample_q(20, rng):
        np.testing.assert_allclose(drv.fk(q), drv_chain_fk(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(drv.fk(q), drv_sdh_fk(q), rtol=0, atol=1e-12)
    ur5e = load_robot("ur5e")
    for q in ur5e.sample_q(1000, rng):
        np.testing.assert_allclose(ur5e.fk(q), ur5e_sdh_fk(q), rtol=0, atol=1e-12)
    # Signs: positive J2 tips the upper arm forward (+x), positive J3 lowers the forearm.
    q = np.zeros(6)
    q[1] = 0.3
    assert drv.fk(q)[0] > 0.534
    q = np.zeros(6)
    q[2] = 0.3
    assert drv.fk(q)[2] < 0.854


def test_fk_shapes_and_dtypes(robot: Robot) -> None:
    rng = np.random.default_rng(3)
    q = robot.sample_q(5, rng)
    p64 = robot.fk(q)
    single = robot.fk(q[2])
    assert single.shape == (3,) and isinstance(single, np.ndarray)
    np.testing.assert_array_equal(single, p64[2])
    assert robot.fk(q.tolist()).dtype == np.float64
    assert robot.fk(np.empty((0, robot.dof))).shape == (0, 3)
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 2e-6)):
        qt = torch.as_tensor(q, dtype=dtype)
        pt = robot.fk(qt)
        assert isinstance(pt, torch.Tensor) and pt.dtype == dtype and pt.shape == (5, 3)
        assert pt.device == qt.device
        np.testing.assert_allclose(pt.double().numpy(), p64, rtol=0, atol=tol)
        assert robot.fk(qt[0]).shape == (3,)
    # A non-contiguous batch gives the same numbers.
    wide = torch.as_tensor(np.repeat(q, 2, axis=0))[::2]
    np.testing.assert_allclose(robot.fk(wide).numpy(), p64, rtol=0, atol=1e-12)


def test_fk_gradient(robot: Robot) -> None:
    rng = np.random.default_rng(4)
    q = torch.tensor(robot.sample_q(3, rng), dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(robot.fk, (q,), eps=1e-6, atol=1e-7)
    # And against MuJoCo's own translational Jacobian of the ee site.
    data = mujoco.MjData(robot.model)
    jacp = np.zeros((3, robot.model.nv))
    site = robot.model.site("ee").id
    for qi in q.detach():
        jac = torch.autograd.functional.jacobian(robot.fk, qi)
        data.qpos[:] = qi.numpy()
        mujoco.mj_kinematics(robot.model, data)
        mujoco.mj_comPos(robot.model, data)
        mujoco.mj_jacSite(robot.model, data, jacp, None, site)
        np.testing.assert_allclose(jac.numpy(), jacp, rtol=0, atol=1e-10)
    # Training minimises a distance through fk: the loss gradient reaches q.
    target = torch.tensor([0.3, 0.2, 0.5], dtype=torch.float64)
    loss = (robot.fk(q) - target).norm(dim=1).sum()
    loss.backward()
    assert q.grad is not None and torch.all(torch.isfinite(q.grad)) and q.grad.abs().sum() > 0


def test_fk_gradient_after_inference_mode(robot: Robot) -> None:
    """Constants first built under inference mode must not break later autograd."""
    robot._chain._cache.clear()
    with torch.inference_mode():
        robot.fk(torch.zeros(robot.dof, dtype=torch.float64))
    robot.fk(np.zeros(robot.dof))
    q = torch.zeros(robot.dof, dtype=torch.float64, requires_grad=True)
    robot.fk(q).sum().backward()
    assert q.grad is not None and q.grad.abs().sum() > 0


def test_fk_bad_inputs(robot: Robot) -> None:
    n = robot.dof
    with pytest.raises(ValueError, match="shape"):
        robot.fk(np.zeros((2, 3, n)))
    with pytest.raises(ValueError, match="dof"):
        robot.fk(np.zeros((4, n + 1)))
    with pytest.raises(ValueError, match="dof"):
        robot.fk(torch.zeros(n - 1))
    with pytest.raises(TypeError):
        robot.fk(torch.zeros((2, n), dtype=torch.int64))
    # NaN / inf in any single joint of any one configuration is caught, on every path.
    for bad in (math.nan, math.inf, -math.inf):
        for j in range(n):
            q = np.full((4, n), 0.1)
            q[2, j] = bad
            with pytest.raises(ValueError, match="NaN or inf"):
                robot.fk(q)
            for dtype in (torch.float32, torch.float64):
                with pytest.raises(ValueError, match="NaN or inf"):
                    robot.fk(torch.as_tensor(q, dtype=dtype))
            with pytest.raises(ValueError, match="NaN or inf"):
                robot.fk(q[2])


def test_fk_rejects_non_hinge_joint() -> None:
    xml = """<mujoco><worldbody><body><joint type="slide" axis="1 0 0"/>
      <geom size="0.1" mass="1"/><site name="ee"/></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(ValueError, match="hinge"):
        _Chain.from_model(model, "ee")


def test_fk_follows_model_tree_with_offsets() -> None:
    """Off-origin anchors, tilted axes, body quats, ref (qpos0): still equal to MuJoCo."""
    xml = """<mujoco><compiler angle="radian"/><worldbody>
      <body pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
        <joint type="hinge" pos="0.05 -0.02 0.1" axis="0.3 -0.5 0.8" ref="0.4"/>
        <geom size="0.05" mass="1"/>
        <body pos="0.2 0 0.1" euler="0.3 -0.2 1.1">
          <joint type="hinge" axis="0 0 -1"/>
          <joint type="hinge" pos="0.1 0.1 0" axis="1 1 0"/>
          <geom size="0.05" mass="1"/>
          <site name="ee" pos="0.1 0.05 -0.2" quat="0.5 0.5 0.5 0.5"/>
        </body></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    chain = _Chain.from_model(model, "ee")
    data = mujoco.MjData(model)
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.uniform(-3, 3, 3)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        p = chain.fk(torch.as_tensor(q[:, None]))[:, 0].numpy()
        np.testing.assert_allclose(p, data.site_xpos[0], rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- joint space


def test_sample_and_clip(robot: Robot) -> None:
    lo, hi = robot.joint_limits
    q = robot.sample_q(2000, np.random.default_rng(6))
    assert q.shape == (2000, robot.dof) and q.dtype == np.float64
    assert np.all(q >= lo) and np.all(q <= hi)
    # Uniform: each joint's sample mean is near its range's middle.
    assert np.all(np.abs(q.mean(0) - (lo + hi) / 2) < 0.05 * (hi - lo))
    np.testing.assert_array_equal(
        robot.sample_q(3, np.random.default_rng(7)), robot.sample_q(3, np.random.default_rng(7))
    )
    with pytest.raises(TypeError):
        robot.sample_q(3, 7)  # type: ignore[arg-type]
    wide = np.stack([lo - 1, hi + 1, (lo + hi) / 2])
    clipped = robot.clip_q(wide)
    np.testing.assert_array_equal(clipped, np.stack([lo, hi, (lo + hi) / 2]))
    qt = torch.tensor(wide, dtype=torch.float32, requires_grad=True)
    ct = robot.clip_q(qt)
    assert ct.dtype == torch.float32
    np.testing.assert_allclose(ct.detach().numpy(), clipped, rtol=1e-6)
    ct.sum().backward()
    np.testing.assert_array_equal(qt.grad.numpy()[2], np.ones(robot.dof))
    np.testing.assert_array_equal(qt.grad.numpy()[0], np.zeros(robot.dof))


# ----------------------------------------------------------------------------- physics


def test_new_data_and_ee_pos(robot: Robot) -> None:
    data = robot.new_data()
    np.testing.assert_array_equal(data.qpos, robot.q_home)
    np.testing.assert_allclose(robot.ee_pos(data), robot.fk(robot.q_home), atol=1e-12)
    q = robot.sample_q(1, np.random.default_rng(8))[0]
    data = robot.new_data(q)
    np.testing.assert_allclose(robot.ee_pos(data), robot.fk(q), atol=1e-12)
    with pytest.raises(ValueError):
        robot.new_data(np.zeros(robot.dof + 1))


def test_new_data_reused_simulates_as_a_new_one() -> None:
    robot = load_robot("panda")  # joint-limit constraints: the warm start matters
    q0, q1, q2, q3 = robot.sample_q(4, np.random.default_rng(12))
    used = robot.new_data(q2)
    robot.settle(used, q3)
    fresh, reused = robot.new_data(q0), robot.new_data(q0, reuse=used)
    assert reused is used
    for d in (fresh, reused):
        robot.settle(d, q1, max_seconds=0.3)
    _same_state(fresh, reused)


def test_settle_reaches_target_with_gravity(robot: Robot) -> None:
    assert robot.model.opt.gravity[2] < -9  # gravity on
    rng = np.random.default_rng(9)
    for _ in range(4):
        q_start, q_target = robot.sample_q(2, rng)
        data = robot.new_data(q_start)
        # the UR5e's joints span 4 pi rad, so its moves are up to twice as long
        limit = 4.0 if robot.name == "ur5e" else 3.0
        t = robot.settle(data, q_target, max_seconds=limit)
        assert math.isfinite(t) and 0 < t <= limit
        assert np.abs(data.qvel).max() < 1e-4
        err = np.linalg.norm(robot.ee_pos(data) - robot.fk(q_target))
        assert err < 0.5e-3, f"{robot.name}: residual {err * 1e3:.3f} mm"


def _same_state(a, b) -> None:
    for f in ("qpos", "qvel", "qacc_warmstart", "ctrl", "site_xpos"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.time == b.time
    assert [w.number for w in a.warning] == [w.number for w in b.warning]


@pytest.mark.parametrize("name", ["drv90l", "panda"])
def test_settle_in_chunks_is_the_step_by_step_loop(name: str) -> None:
    """Same result and same state, bit for bit: settled mid-chunk, at the limit, not
    still (a limit off the chunk grid), a longer hold window, and one settle after another
    (the warm start carried on); MuJoCo's warning counts kept."""
    robot = load_robot(name)
    rng = np.random.default_rng(4)
    cases = [(3.0, 0.01), (3.0, 0.2), (0.05, 0.01), (0.37, 0.01)]
    for max_s, hold in cases:
        q0, q1, q2 = robot.sample_q(3, rng)
        a, b = robot.new_data(q0), robot.new_data(q0)
        for d in (a, b):
            d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 2
        for qt in (q1, q2):
            got = robot.settle(a, qt, max_seconds=max_s, hold_seconds=hold)
            want = robot.settle_by_steps(b, qt, max_seconds=max_s, hold_seconds=hold)
            assert got == want
            _same_state(a, b)
    assert math.isinf(got) or got > 0


def test_settle_that_diverges_goes_as_step_by_step(tmp_path, monkeypatch) -> None:
    """mj_step warns and resets the data where the model diverges; the chunked settle
    must end where the step-by-step loop does then too."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT here
    robot = load_robot("panda")
    q0, q1 = robot.sample_q(2, np.random.default_rng(5))
    a, b = robot.new_data(q0), robot.new_data(q0)
    for d in (a, b):
        d.qvel[:] = 1e20  # MuJoCo: "Nan, Inf or huge value in QVEL"
    assert robot.settle(a, q1) == robot.settle_by_steps(b, q1)
    _same_state(a, b)
    assert a.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number == 1


def test_settle_reports_not_still() -> None:
    robot = load_robot("panda")
    lo, hi = robot.joint_limits
    data = robot.new_data(lo + 0.1 * (hi - lo))
    assert robot.settle(data, hi - 0.1 * (hi - lo), max_seconds=0.05) == math.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        robot.settle(data, np.full(robot.dof, math.nan))
    with pytest.raises(ValueError, match="dof"):
        robot.settle(data, np.zeros(robot.dof - 1))


def test_joint_limits_are_copies_torch_takes_without_a_warning():
    import warnings

    robot = load_robot("panda")
    lo, hi = robot.joint_limits
    lo[0] = 99.0  # a copy: the shared robot keeps its limits
    assert robot.joint_limits[0][0] != 99.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        torch.as_tensor(robot.joint_limits[1])
