<!--
  Universal Robots UR5e, 6 DoF arm (no tool), written for STAR from published numbers.

  Kinematics: the vendor's standard DH table, as quoted in shared/reference/robots.md
  (T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)):
    d = (0.1625, 0, 0, 0.1333, 0.0997, 0.0996) m, a = (0, -0.425, -0.3922, 0, 0, 0) m,
    alpha = (90, 0, 0, 90, -90, 0) deg.
  Each body below is one DH frame: body i+1 sits at pos (a_i, 0, d_i) in body i, turned by
  alpha_i about x, and its hinge is its own z axis; the "ee" site (the tool flange centre)
  is at (0, 0, d_6) in link6. Check value: at q = 0 the flange is at
  (-0.8172, -0.2329, 0.0628) m (tests/test_ur5e.py checks this and 1000 random poses
  against an independent DH product). Joint ranges: -360 .. 360 deg on every joint, as
  published (robots.md: -2 pi .. 2 pi).

  Link masses (kg), the vendor's published dynamics table, link 1 to 6:
  3.761, 8.058, 2.846, 1.37, 1.3, 0.365. Joint torque limits: the vendor's 150 N m
  (base, shoulder, elbow) and 28 N m (the three wrist joints). Geometry is ours: capsules
  along each DH offset; MuJoCo derives centres of mass and inertias from them. Armature,
  damping and the servo gains are our assumption (the DRV90L's, an arm of the same reach
  class; bench/servo_settle.py measures the settling).

  Collisions off (contype = conaffinity = 0), gravity compensated on every link and routed
  through the actuators, one `position` servo per joint: as in drv90l.xml.
-->
<mujoco model="ur5e">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.7 0.75 0.8 1"/>
    <joint type="hinge" axis="0 0 1" limited="true" range="-360 360" actuatorgravcomp="true"/>
    <position inheritrange="1"/>
    <default class="size3">
      <joint armature="0.1" damping="0.5" actuatorfrcrange="-150 150"/>
      <position kp="2000" kv="150"/>
    </default>
    <default class="size1">
      <joint armature="0.02" damping="0.1" actuatorfrcrange="-28 28"/>
      <position kp="300" kv="8"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 -1 2.5" dir="0 0.4 -1"/>
    <geom name="floor" type="plane" size="1.5 1.5 0.05" pos="0 0 -0.02" rgba="0.3 0.35 0.4 1"/>
    <body name="base">
      <geom type="cylinder" fromto="0 0 -0.02 0 0 0.05" size="0.075" mass="4.0"
            rgba="0.25 0.25 0.25 1"/>
      <body name="link1" gravcomp="1">
        <joint name="shoulder_pan" class="size3"/>
        <geom fromto="0 0 0 0 0 0.1625" size="0.06" mass="3.761"/>
        <body name="link2" pos="0 0 0.1625" axisangle="1 0 0 90" gravcomp="1">
          <joint name="shoulder_lift" class="size3"/>
          <geom fromto="0 0 0 -0.425 0 0" size="0.055" mass="8.058"/>
          <body name="link3" pos="-0.425 0 0" gravcomp="1">
            <joint name="elbow" class="size3"/>
            <geom fromto="0 0 0 -0.3922 0 0" size="0.045" mass="2.846"/>
            <body name="link4" pos="-0.3922 0 0" gravcomp="1">
              <joint name="wrist_1" class="size1"/>
              <geom fromto="0 0 0 0 0 0.1333" size="0.04" mass="1.37"/>
              <body name="link5" pos="0 0 0.1333" axisangle="1 0 0 90" gravcomp="1">
                <joint name="wrist_2" class="size1"/>
                <geom fromto="0 0 0 0 0 0.0997" size="0.04" mass="1.3"/>
                <body name="link6" pos="0 0 0.0997" axisangle="1 0 0 -90" gravcomp="1">
                  <joint name="wrist_3" class="size1"/>
                  <geom type="cylinder" fromto="0 0 0 0 0 0.0996" size="0.032" mass="0.365"
                        rgba="0.25 0.25 0.25 1"/>
                  <site name="ee" pos="0 0 0.0996" size="0.01" rgba="1 0.2 0.2 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" class="size3"/>
    <position name="shoulder_lift" joint="shoulder_lift" class="size3"/>
    <position name="elbow" joint="elbow" class="size3" kv="80"/>
    <position name="wrist_1" joint="wrist_1" class="size1"/>
    <position name="wrist_2" joint="wrist_2" class="size1"/>
    <position name="wrist_3" joint="wrist_3" class="size1"/>
  </actuator>

  <keyframe>
    <!-- Arm up, elbow bent, wrist down: inside every range. -->
    <key name="home" qpos="0 -1.5708 1.5708 -1.5708 -1.5708 0"
         ctrl="0 -1.5708 1.5708 -1.5708 -1.5708 0"/>
  </keyframe>
</mujoco>
