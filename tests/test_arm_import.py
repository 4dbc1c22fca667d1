"""A user's arm file: MJCF / URDF import, locked joints, the floor, refs in pools.

The arm files below are written here, in the styles users bring: a URDF with a continuous
base joint, a fixed tool link and a collision mesh that is not on disk; an MJCF in the
style of public model collections (default classes, `general` actuators, a gripper with a
tendon and an equality, a keyframe, a meshdir with no meshes, no end-effector site),
with the Panda's published kinematics, so its FK must equal models/panda.xml's.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from star.cli import main
from star.kinematics import robots
from star.kinematics.robots import load_robot, parse_ref, robot_ref
from star.kinematics.task_space import (
    UnreachableTargetError,
    _joint1_is_base_yaw,
    fit_task_space,
    sample_targets,
)

_INERTIAL = '<inertial><mass value="{m}"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'  # noqa: E501


def _urdf(first_axis: str = "0 0 1") -> str:
    def link(name: str, m: float, extra: str = "") -> str:
        return f'<link name="{name}">{_INERTIAL.format(m=m)}{extra}</link>'

    mesh = '<collision><geometry><mesh filename="package://arm3/meshes/l1.stl"/></geometry></collision>'  # noqa: E501
    return f"""<?xml version="1.0"?>
<robot name="arm3">
  {link("base_link", 2.0)}
  <joint name="yaw" type="continuous"><parent link="base_link"/><child link="l1"/>
    <origin xyz="0 0 0.2"/><axis xyz="{first_axis}"/></joint>
  {link("l1", 1.0, mesh)}
  <joint name="pitch" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="50" velocity="2"/></joint>
  {link("l2", 1.0)}
  <joint name="elbow" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="30" velocity="2"/></joint>
  {link("l3", 0.5)}
  <joint name="flange" type="fixed"><parent link="l3"/><child link="tool0"/><origin xyz="0.25 0 0"/></joint>
  <link name="tool0"/>
</robot>
"""  # noqa: E501


def _arm3_fk(q: np.ndarray) -> np.ndarray:
    """tool0 of the URDF above, by hand: yaw about z, then two pitches about y."""
    q1, q2, q3 = q
    # in the arm's vertical plane: x forward, z up; +pitch about +y tips x towards -z
    reach = 0.3 * math.cos(q2) + 0.25 * math.cos(q2 + q3)
    z = 0.3 - 0.3 * math.sin(q2) - 0.25 * math.sin(q2 + q3)
    return np.array([reach * math.cos(q1), reach * math.sin(q1), z])


# The Panda's published kinematics (modified DH, as models/panda.xml) in the body-quat
# style of public MJCF collections.
_PANDA_CHAIN = [
    ('pos="0 0 0.333"', ""),
    ('quat="1 -1 0 0"', 'range="-1.7628 1.7628"'),
    ('pos="0 -0.316 0" quat="1 1 0 0"', ""),
    ('pos="0.0825 0 0" quat="1 1 0 0"', 'range="-3.0718 -0.0698"'),
    ('pos="-0.0825 0.384 0" quat="1 -1 0 0"', ""),
    ('quat="1 1 0 0"', 'range="-0.0175 3.7525"'),
    ('pos="0.088 0 0" quat="1 1 0 0"', ""),
]


def _panda_mjcf() -> str:
    body, close = "", ""
    for k, (frame, rng) in enumerate(_PANDA_CHAIN, start=1):
        body += (
            f'<body name="link{k}" {frame}><inertial mass="1" pos="0 0 0" '
            f'diaginertia="0.01 0.01 0.01"/><joint name="joint{k}" {rng}/>'
            f'<geom mesh="link{k}" class="visual"/>'
        )
        close += "</body>"
    fingers = "".join(
        f'<body name="{side}_finger" pos="0 0 0.0584"><inertial mass="0.015" pos="0 0 0" '
        f'diaginertia="1e-6 1e-6 1e-6"/><joint name="finger_{side}" class="finger"/></body>'
        for side in ("left", "right")
    )
    hand = (
        '<body name="link8" pos="0 0 0.107"><body name="hand" quat="0.9238795 0 0 -0.3826834">'
        f'<inertial mass="0.7" pos="0 0 0.03" diaginertia="0.001 0.002 0.002"/>{fingers}'
        "</body></body>"
    )
    meshes = "".join(f'<mesh name="link{k}" file="link{k}.obj"/>' for k in range(1, 8))
    acts = "".join(
        f'<general class="panda" joint="joint{k}" gainprm="2000" biasprm="0 -2000 -200"/>'
        for k in range(1, 8)
    )
    return f"""<mujoco model="panda_user">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>
  <default><default class="panda">
    <joint armature="0.1" damping="1" axis="0 0 1" range="-2.8973 2.8973"/>
    <general dyntype="none" biastype="affine" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <default class="finger"><joint axis="0 1 0" type="slide" range="0 0.04"/></default>
    <default class="visual"><geom type="mesh" contype="0" conaffinity="0"/></default>
  </default></default>
  <asset>{meshes}</asset>
  <worldbody><body name="link0" childclass="panda">
    <inertial mass="0.6" pos="0 0 0.05" diaginertia="0.003 0.004 0.004"/>
    {body}{hand}{close}
  </body></worldbody>
  <tendon><fixed name="split"><joint joint="finger_left" coef="0.5"/>
    <joint joint="finger_right" coef="0.5"/></fixed></tendon>
  <equality><joint joint1="finger_left" joint2="finger_right"/></equality>
  <actuator>{acts}<general class="panda" tendon="split" ctrlrange="0 255"
    gainprm="0.0157 0 0" biasprm="0 -100 -10"/></actuator>
  <keyframe><key name="home" qpos="0 0 0 -1.57079 0 1.57079 -0.7853 0.04 0.04"/></keyframe>
</mujoco>
"""


def _tiny_train(robot: str, out, *extra: str) -> list[str]:
    """`star train` arguments for a seconds-long FK pool (P = 2, partition 0 only)."""
    return [
        "train", "--robot", robot, *extra, "--budget", "2KiB", "--partitions", "2", "--only",
        "0", "--trainer", "fk", "--fk-steps", "20", "--eval-targets", "5", "--bank-size",
        "2000", "--out", str(out),
    ]  # fmt: skip


@pytest.fixture
def urdf(tmp_path):
    path = tmp_path / "arm3.urdf"
    path.write_text(_urdf())
    return path


@pytest.fixture
def panda_file(tmp_path):
    path = tmp_path / "panda_user.xml"
    path.write_text(_panda_mjcf())
    return path


def test_urdf_arm_with_a_fixed_tool_link_and_a_continuous_joint(urdf):
    r = load_robot(str(urdf), ee="tool0")
    assert r.dof == 3 and r.joint_names == ("yaw", "pitch", "elbow")
    lo, hi = r.joint_limits
    np.testing.assert_allclose(lo, [-math.pi, -1.5, -2.5])
    np.testing.assert_allclose(hi, [math.pi, 1.5, 2.5])
    notes = " ".join(r.notes)
    assert "[-pi, pi]" in notes and "yaw" in notes  # the continuous joint's stated range
    for q in r.sample_q(50, np.random.default_rng(0)):
        np.testing.assert_allclose(r.fk(q), _arm3_fk(q), atol=1e-12)
    # without --ee the last body of the chain (the fused-by-default tool link) is taken
    r2 = load_robot(str(urdf))
    assert "tool0" in " ".join(r2.notes)
    np.testing.assert_allclose(r2.fk(np.zeros(3)), [0.55, 0, 0.3], atol=1e-12)
    # the servo the import adds settles on a target
    a, b = r.sample_q(2, np.random.default_rng(1))
    data = r.new_data(a)
    assert math.isfinite(r.settle(data, b))
    assert np.linalg.norm(r.ee_pos(data) - r.fk(b)) < 1e-4
    assert _joint1_is_base_yaw(r) == 1.0


def test_collection_style_mjcf_matches_the_shipped_panda(panda_file):
    r = load_robot(str(panda_file))
    ours = load_robot("panda")
    assert r.dof == 7 and r.ref == str(panda_file.resolve())
    notes = "\n".join(r.notes)
    assert "mesh file(s) the model uses are not on disk" in notes  # skipped, said so
    assert "'hand'" in notes  # the end effector taken, printed
    assert "finger_left" in notes  # the gripper is held, said so
    assert "8 actuator(s)" in notes and "1 tendon(s)" in notes and "1 equality" in notes
    q = ours.sample_q(200, np.random.default_rng(2))
    np.testing.assert_allclose(r.fk(q), ours.fk(q), atol=1e-9)
    np.testing.assert_allclose(r.q_home, [0, 0, 0, -1.57079, 0, 1.57079, -0.7853])
    np.testing.assert_allclose(r.joint_limits[0], ours.joint_limits[0])


def test_locked_joints_fold_into_the_chain(panda_file):
    full = load_robot(str(panda_file))
    locked = load_robot(str(panda_file), lock={"joint4": -1.0, "joint7": 0.3})
    assert locked.dof == 5 and "joint4" not in locked.joint_names
    q = full.sample_q(100, np.random.default_rng(3))
    q[:, 3], q[:, 6] = -1.0, 0.3
    np.testing.assert_allclose(locked.fk(np.delete(q, [3, 6], 1)), full.fk(q), atol=1e-9)
    # the ref carries the locks, and rebuilds the same robot
    assert load_robot(locked.ref) is locked
    assert parse_ref(locked.ref)[2] == {"joint4": -1.0, "joint7": 0.3}


def test_shipped_dof_variants():
    drv = load_robot("drv90l")
    five, four = load_robot("drv90l-5dof"), load_robot("drv90l-4dof")
    assert (five.dof, four.dof) == (5, 4)
    q = drv.sample_q(100, np.random.default_rng(4))
    q[:, 5] = 0.0
    np.testing.assert_allclose(five.fk(q[:, :5]), drv.fk(q), atol=1e-12)
    q[:, 3] = 0.0
    np.testing.assert_allclose(four.fk(q[:, [0, 1, 2, 4]]), drv.fk(q), atol=1e-12)
    with pytest.raises(ValueError, match="already locks"):
        load_robot("drv90l-5dof", lock={"J1": 0.0})


_CUBE = (
    '<body name="cube" pos="0.5 0 0"><freejoint/><geom type="box" size="0.02 0.02 0.02"/></body>'
)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda s: s.replace("<worldbody>", f"<worldbody>{_CUBE}"), "free joint"),
        (lambda s: s.replace('name="joint3"', 'name="joint3" type="ball"'), "ball"),
        (
            lambda s: s.replace('name="joint3"', 'name="joint3" type="slide"'),
            "prismatic",
        ),
        (lambda s: s.replace("<mujoco", "<mujo"), "cannot be read"),
    ],
)
def test_files_that_are_not_arms_get_one_clear_error(tmp_path, edit, message):
    text = edit(_panda_mjcf())
    path = tmp_path / "bad.xml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_robot(str(path))


def test_bad_names_are_clear_errors(tmp_path, panda_file):
    with pytest.raises(ValueError, match="neither a site nor a body"):
        load_robot(str(panda_file), ee="gripper_tip")
    with pytest.raises(ValueError, match="not joints"):
        load_robot(str(panda_file), lock={"joint9": 0.0})
    with pytest.raises(ValueError, match="does not exist"):
        load_robot(str(tmp_path / "missing.urdf"))
    with pytest.raises(ValueError, match="cannot read option"):
        load_robot("panda?colour=red")


def test_first_joint_not_a_base_yaw_is_a_stated_fallback(tmp_path, capsys):
    path = tmp_path / "tilted.urdf"
    path.write_text(_urdf(first_axis="1 0 0"))
    r = load_robot(str(path), ee="tool0")
    assert _joint1_is_base_yaw(r) == 0.0
    out = tmp_path / "pool"
    args = _tiny_train(str(path), out, "--ee", "tool0")
    assert main(args) == 0
    assert "each partition trains from its own start" in capsys.readouterr().err


def test_floor_cuts_the_task_space_and_predict_refuses_below_it(urdf, tmp_path, capsys):
    free = load_robot(str(urdf), ee="tool0")
    floored = load_robot(str(urdf), ee="tool0", floor=0.1)
    assert free is not floored and floored.floor_z == 0.1
    b = fit_task_space(floored)
    assert b.z_min == 0.1 and fit_task_space(free).z_min is None
    xyz, _ = sample_targets(floored, 4, 1, 300, np.random.default_rng(5))
    assert (xyz[:, 2] >= 0.1).all()
    assert (floored.sample_reachable(300, np.random.default_rng(6))[0][:, 2] >= 0.1).all()
    with pytest.raises(UnreachableTargetError, match="floor"):
        b.check([0.3, 0.0, 0.05])
    # a pool records the floor in its robot ref; its policy refuses a target below it
    out = tmp_path / "pool"
    args = _tiny_train(str(urdf), out, "--ee", "tool0", "--floor", "0.1")
    assert main(args) == 0
    meta = json.loads((out / "pool.json").read_text())
    assert meta["robot"] == robot_ref(str(urdf.resolve()), "tool0", None, 0.1)
    from star.deploy.policy import PoolPolicy

    pol = PoolPolicy.load(out)
    assert pol.robot is floored
    inside = [0.35, 0.01, 0.3]
    assert pol.in_task_space(inside) and not pol.in_task_space([0.35, 0.01, 0.05])
    assert pol.predict(inside).shape == (3,)
    with pytest.raises(UnreachableTargetError):
        pol.predict([0.35, 0.01, 0.05])
    # the same options again continue the pool; another floor is refused
    args[args.index("0.1")] = "0.2"
    assert main(args) == 2
    assert "another floor" in capsys.readouterr().err


def test_user_arm_through_info_train_eval_export(urdf, tmp_path, capsys):
    assert main(["info", "--robot", str(urdf), "--ee", "tool0", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["dof"] == 3 and info["floor_z_m"] == 0.0 and info["notes"]
    out = tmp_path / "pool"
    args = _tiny_train(str(urdf), out, "--ee", "tool0")
    assert main(args) == 0
    assert main(["eval", "--pool", str(out), "--partition", "0", "--targets", "5"]) == 0
    header = tmp_path / "arm3.h"
    args = ["export", "--pool", str(out), "--partition", "0", "--header", str(header)]
    assert main(args) == 0 and "STAR_OUTPUT_DIM 3" in header.read_text()
    # the pool names its arm by path; moved elsewhere, --robot names it anew
    moved = tmp_path / "elsewhere" / "arm3.urdf"
    moved.parent.mkdir()
    urdf.rename(moved)
    robots._CACHE.clear()  # as a new process would find it
    capsys.readouterr()
    assert main(["eval", "--pool", str(out), "--partition", "0", "--targets", "5"]) == 2
    assert "--robot PATH" in capsys.readouterr().err
    args = ["eval", "--pool", str(out), "--partition", "0", "--targets", "5"]
    assert main([*args, "--robot", str(moved)]) == 0
    # another arm's file is refused
    moved.write_text(_urdf().replace("0.25 0 0", "0.26 0 0"))
    robots._CACHE.clear()
    assert main([*args, "--robot", str(moved)]) == 2
    assert "different model file" in capsys.readouterr().err


def test_an_arm_standing_straight_up_at_zero_still_has_sectors_behind_it(tmp_path):
    # an iiwa-like zero pose: the flange on the z axis; joint 1 limited to +-166 deg
    text = _urdf().replace('origin xyz="0.3 0 0"', 'origin xyz="0 0 0.3"')
    text = text.replace('origin xyz="0.25 0 0"', 'origin xyz="0 0 0.25"')
    text = text.replace(
        'type="continuous"><parent link="base_link"/><child link="l1"/>\n    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/>',  # noqa: E501
        'type="revolute"><parent link="base_link"/><child link="l1"/>\n    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="-2.9" upper="2.9" effort="50" velocity="2"/>',  # noqa: E501
    )
    path = tmp_path / "upright.urdf"
    path.write_text(text)
    robot = load_robot(str(path), ee="tool0")
    np.testing.assert_allclose(robot.fk(np.zeros(3))[:2], 0.0, atol=1e-12)
    from star.learning.arm_family import wrap_sectors

    # it raised "does not turn a reach" before; this arm pitches forward and back alike,
    # so no sector is behind it
    assert wrap_sectors(robot, 16) == {}
    # upright at zero but bending only forward: the mean reach points the arm, and the
    # sectors just past joint 1's +-170 deg get windows
    fwd = text.replace('lower="-1.5" upper="1.5"', 'lower="0.0" upper="1.5"')
    fwd = fwd.replace('lower="-2.5" upper="2.5"', 'lower="0.0" upper="2.5"')
    fwd = fwd.replace('lower="-2.9" upper="2.9"', 'lower="-2.97" upper="2.97"')
    path.write_text(fwd)
    robots._CACHE.clear()
    assert wrap_sectors(load_robot(str(path), ee="tool0"), 128)


def test_bad_options_are_one_clear_error_each(urdf, tmp_path, capsys):
    # each raised something else, or was accepted, before (a hostile-user round)
    cases = [
        (dict(floor=100.0), "above almost all"),  # a RuntimeError after a minute
        (dict(lock={"elbow": 3.0}), "outside the joint's range"),  # accepted
        (dict(lock=["elbow"]), "lock must be a dict"),  # AttributeError
        (dict(lock={"elbow": None}), "finite radians"),  # TypeError
        (dict(ee=""), "end effector must be"),  # taken as no ee
        (dict(floor=[0.1]), "finite height"),  # TypeError
    ]
    for kw, message in cases:
        with pytest.raises(ValueError, match=message):
            r = load_robot(str(urdf), **{"ee": "tool0", **kw})
            fit_task_space(r)
    with pytest.raises(ValueError, match="finite radians"):
        load_robot(f"{urdf}?ee=tool0&lock=elbow:nan")
    assert load_robot(urdf, ee="tool0").dof == 3  # a pathlib.Path is a path
    base = ["info", "--robot", str(urdf), "--ee", "tool0"]
    assert main([*base, "--lock", "elbow=0", "--lock", "elbow=0.5"]) == 2
    assert "given twice" in capsys.readouterr().err
    assert main(["info", "--robot", str(urdf), "--ee", ""]) == 2
    assert "--ee is empty" in capsys.readouterr().err


def test_zero_size_arm_and_odd_file_names(tmp_path, capsys):
    still = tmp_path / "still.urdf"  # every joint turns the flange about itself
    still.write_text(_urdf().replace('origin xyz="0.3 0 0"', 'origin xyz="0 0 0"')
                     .replace('origin xyz="0.25 0 0"', 'origin xyz="0 0 0"')
                     .replace('origin xyz="0 0 0.1"', 'origin xyz="0 0 0"'))  # fmt: skip
    with pytest.raises(ValueError, match="does not move"):
        load_robot(str(still), ee="tool0")
    odd = tmp_path / "my arm?v2.urdf"  # a file whose name has a "?"
    odd.write_text(_urdf())
    assert load_robot(str(odd), ee="tool0").dof == 3
    assert main(["info", "--robot", str(odd), "--ee", "tool0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["dof"] == 3
    upper = tmp_path / "ARM.URDF"
    upper.write_text(_urdf())
    with pytest.raises(ValueError, match="lower-case .xml"):
        load_robot(str(upper))


def test_a_reference_keeps_its_floor_unless_told(urdf, capsys):
    ref = f"{urdf}?ee=tool0&floor=0.05"
    for extra, floor in (([], 0.05), (["--floor", "0.1"], 0.1), (["--no-floor"], None)):
        assert main(["info", "--robot", ref, "--json", *extra]) == 0
        assert json.loads(capsys.readouterr().out)["floor_z_m"] == floor


def test_a_renamed_copy_of_the_arm_file_is_the_same_arm(urdf, tmp_path, capsys):
    out = tmp_path / "pool"
    args = _tiny_train(str(urdf), out, "--ee", "tool0")
    assert main(args) == 0
    copy = tmp_path / "renamed.urdf"
    copy.write_bytes(urdf.read_bytes())
    args = ["eval", "--pool", str(out), "--partition", "0", "--targets", "5"]
    assert main([*args, "--robot", str(copy)]) == 0
    assert main([*args, "--robot", "nonsense"]) == 2
    assert "unknown robot 'nonsense'" in capsys.readouterr().err


def test_third_round_of_hostile_input(urdf, tmp_path, capsys):
    # each was accepted silently, or a bare errno message, before
    for ref in ("panda?lock=joint1:0,joint1:0.5", "panda?floor=0.5&floor=0.2"):
        with pytest.raises(ValueError, match="twice"):
            load_robot(ref)
    assert load_robot("panda", lock={"joint1": np.float32(0.25)}).dof == 6  # a numpy real
    for bad in (dict(lock={"joint1": True}), dict(floor=True)):
        with pytest.raises(ValueError, match="finite"):
            load_robot("panda", **bad)
    noext = tmp_path / "arm"
    noext.write_text(_urdf())
    with pytest.raises(ValueError, match="lower-case .xml"):
        load_robot(str(noext))
    out = tmp_path / "pool"
    args = _tiny_train(str(urdf), out, "--ee", "tool0")
    assert main(args) == 0
    ev = ["eval", "--pool", str(out), "--partition", "0", "--targets", "5"]
    assert main([*ev, "--robot", f"{urdf}?floor=0.9"]) == 2  # another floor: refused
    assert "trained with the floor at 0.0" in capsys.readouterr().err
    part = json.loads((out / "pool.json").read_text())["partitions"]["0"]["file"]
    (out / part).unlink()
    (out / part).mkdir()  # a folder where the partition file was
    assert main(ev) == 2
    assert "not a regular file" in capsys.readouterr().err
    (out / part).rmdir()
    fifo = tmp_path / "fifo-pool"
    fifo.mkdir()
    os.mkfifo(fifo / "pool.json")
    assert main(["eval", "--pool", str(fifo), "--targets", "5"]) == 2
    assert "pool.json is not a regular file" in capsys.readouterr().err
    assert main(["pools", "--dir", str(tmp_path / "nowhere")]) == 2
    assert "is not a folder" in capsys.readouterr().err
