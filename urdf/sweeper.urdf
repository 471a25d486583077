<?xml version="1.0"?>
<!--
  The Sweeper mobile manipulator (seed 000: Korayem & Nakhaei, "Design and performance tests of
  a mobile mechanical manipulator"), as a kinematic description for manipcal.

  From the seed:
    wheel radius           r    = 75 mm    (eq. 14)
    wheel-to-centre        l    = 88 mm    (eq. 9; wheel track 2 l = 176 mm)
    gearbox                beta = 4 : 1    (drive and arm, Sec. 2, Table 1)
    step angle                  = 1.8 deg  (stepper motors, Table 1, eq. 14)
    total mass                  = 5 kg     (Table 1)
    gripper 1 (eq. 1-3): X1 = x + (k + b cos phi3) cos theta, Y1 = y + (k + b cos phi3) sin theta,
                         Z1 = r + h + b sin phi3
    gripper 2 (eq. 4-6): X2 = x + k cos theta, Y2 = y + k sin theta, Z2 = const

  NOT in the seed (its Fig. 4 gives the symbols only); plausible values chosen here, also in
  mobile/robots/sweeper.toml and manipcal.mobile.sweeper_stats.SWEEPER_GEOMETRY:
    k  = 120 mm  forward distance from the robot centre (wheel-axle midpoint) to the arm pivot
                 and to gripper 2
    b  = 200 mm  arm length, pivot to gripper 1
    h  = 150 mm  height of the arm pivot above the wheel axle (pivot at r + h above the ground)
    z2 =  60 mm  height of the fixed gripper 2 above the ground (the seed's "cte")
    masses and inertias: rough boxes and cylinders adding up to the seed's 5 kg.

  Frames: base_link lies on the ground below the wheel-axle midpoint (the seed's (x, y)), x
  forward, z up. Load with a planar root joint:
      pin.buildModelFromUrdf(path, pin.JointModelPlanar())
  whose q = (x, y, cos theta, sin theta) is the seed's base pose (x, y, theta).

  Arm: a parallelogram keeps the gripper level. It is written as two revolute joints:
  arm_joint (phi3, positive raises the arm; axis -y so that +x tilts to +z) and
  gripper1_level_joint, which mimics arm_joint with multiplier -1 so the gripper's orientation
  stays that of the base. Pinocchio 4.1 reads <mimic> only when buildModelFromUrdf(...,
  mimic=True); by default the mimicking joint becomes an independent revolute joint whose q the
  caller must set to -phi3 (see tests/test_sweeper_urdf.py). Neither joint changes the gripper's
  position, only its orientation.
-->
<robot name="sweeper">

  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><box size="0.22 0.15 0.12"/></geometry>
    </visual>
    <inertial>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <mass value="3.49"/>
      <inertia ixx="0.0107" ixy="0" ixz="0" iyy="0.0183" iyz="0" izz="0.0207"/>
    </inertial>
  </link>

  <!-- Wheels: axle at height r = 0.075 m, at y = +-l = +-0.088 m; both roll along +x. -->
  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left"/>
    <origin xyz="0 0.088 0.075" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="wheel_left">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.075" length="0.02"/></geometry>
    </visual>
    <inertial>
      <mass value="0.3"/>
      <inertia ixx="0.000432" ixy="0" ixz="0" iyy="0.000844" iyz="0" izz="0.000432"/>
    </inertial>
  </link>

  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right"/>
    <origin xyz="0 -0.088 0.075" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="wheel_right">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.075" length="0.02"/></geometry>
    </visual>
    <inertial>
      <mass value="0.3"/>
      <inertia ixx="0.000432" ixy="0" ixz="0" iyy="0.000844" iyz="0" izz="0.000432"/>
    </inertial>
  </link>

  <!-- Arm pivot at (k, 0, r + h) = (0.120, 0, 0.225); phi3 = 0 points the arm along +x. -->
  <joint name="arm_joint" type="revolute">
    <parent link="base_link"/>
    <child link="arm"/>
    <origin xyz="0.120 0 0.225" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.2" upper="1.5707963267948966" effort="10" velocity="1.0"/>
  </joint>
  <link name="arm">
    <visual>
      <origin xyz="0.100 0 0" rpy="0 0 0"/>
      <geometry><box size="0.200 0.02 0.02"/></geometry>
    </visual>
    <inertial>
      <origin xyz="0.100 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.000027" ixy="0" ixz="0" iyy="0.00135" iyz="0" izz="0.00135"/>
    </inertial>
  </link>

  <!-- Parallelogram: the level joint at the arm tip (b = 0.200 m) undoes the arm rotation. -->
  <joint name="gripper1_level_joint" type="revolute">
    <parent link="arm"/>
    <child link="gripper1_mount"/>
    <origin xyz="0.200 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5707963267948966" upper="1.2" effort="10" velocity="1.0"/>
    <mimic joint="arm_joint" multiplier="-1" offset="0"/>
  </joint>
  <link name="gripper1_mount">
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
  </link>

  <!-- Gripper 1: its frame is the gripper point of eq. (1)-(3). -->
  <joint name="gripper1_joint" type="fixed">
    <parent link="gripper1_mount"/>
    <child link="gripper1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="gripper1">
    <visual>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <geometry><box size="0.06 0.05 0.03"/></geometry>
    </visual>
    <inertial>
      <mass value="0.25"/>
      <inertia ixx="0.00007" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.00013"/>
    </inertial>
  </link>

  <!-- Gripper 2, fixed in front: (k, 0, z2) = (0.120, 0, 0.060), eq. (4)-(6). -->
  <joint name="gripper2_joint" type="fixed">
    <parent link="base_link"/>
    <child link="gripper2"/>
    <origin xyz="0.120 0 0.060" rpy="0 0 0"/>
  </joint>
  <link name="gripper2">
    <visual>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <geometry><box size="0.06 0.05 0.03"/></geometry>
    </visual>
    <inertial>
      <mass value="0.25"/>
      <inertia ixx="0.00007" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.00013"/>
    </inertial>
  </link>

</robot>
