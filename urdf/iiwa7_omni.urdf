<?xml version="1.0"?>
<!--
  A KUKA LBR iiwa 7 R800 (the arm of urdf/iiwa7.urdf, unchanged: its comment below) on a
  three-wheel omnidirectional platform, for manipcal's mobile-manipulator calibration.

  The platform is NOT a product: its dimensions are CHOSEN here as those of a plausible round
  omni base able to carry a 24 kg arm (the size class of research platforms that carry an iiwa):
    wheel radius            r = 0.076 m   (152 mm / 6 in omni wheels)
    wheel centre distance   L = 0.300 m   (wheels at polar angles -60, 60, 180 deg, the layout of
                                           the three-wheel omni base of "Localization of redundant
                                           robotic systems with wheeled mobile base: Theory and
                                           experiment" and of mobile/robots/optiodom_omni3.toml)
    rolling direction       tangential, yaw = polar angle - 90 deg (the axle points radially out,
                                           joint axis x of a frame turned by the polar angle)
    platform top            0.450 m above the floor
    arm mount               iiwa_link_0 at (0.10, 0, 0.45) m in base_footprint (ahead of the centre,
                                           so the arm's weight tilts the platform forward)
    platform mass           60 kg (a box 0.70 x 0.70 x 0.35 m), 1.5 kg per wheel
  Frames: base_footprint lies on the floor at the platform centre, x forward, z up. The wheel
  joints are continuous; their order here (omni_wheel_1..3) is the order of the w1..w3 columns
  of a session CSV.
-->
<robot name="iiwa7_omni">
  <link name="base_footprint"/>
  <joint name="base_link_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.275" rpy="0 0 0"/>
      <geometry><box size="0.70 0.70 0.35"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.275" rpy="0 0 0"/>
      <geometry><box size="0.70 0.70 0.35"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.275" rpy="0 0 0"/>
      <mass value="60.0"/>
      <inertia ixx="3.06" ixy="0" ixz="0" iyy="3.06" iyz="0" izz="4.9"/>
    </inertial>
  </link>

  <joint name="omni_wheel_1_joint" type="continuous">
    <parent link="base_footprint"/>
    <child link="omni_wheel_1"/>
    <origin xyz="0.150000 -0.259808 0.076" rpy="0 0 -1.047197551196598"/>
    <axis xyz="1 0 0"/>
  </joint>
  <link name="omni_wheel_1">
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.076" length="0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.076" length="0.05"/></geometry>
    </collision>
    <inertial>
      <mass value="1.5"/>
      <inertia ixx="0.0043" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0025"/>
    </inertial>
  </link>

  <joint name="omni_wheel_2_joint" type="continuous">
    <parent link="base_footprint"/>
    <child link="omni_wheel_2"/>
    <origin xyz="0.150000 0.259808 0.076" rpy="0 0 1.047197551196598"/>
    <axis xyz="1 0 0"/>
  </joint>
  <link name="omni_wheel_2">
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.076" length="0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.076" length="0.05"/></geometry>
    </collision>
    <inertial>
      <mass value="1.5"/>
      <inertia ixx="0.0043" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0025"/>
    </inertial>
  </link>

  <joint name="omni_wheel_3_joint" type="continuous">
    <parent link="base_footprint"/>
    <child link="omni_wheel_3"/>
    <origin xyz="-0.300000 0.000000 0.076" rpy="0 0 3.141592653589793"/>
    <axis xyz="1 0 0"/>
  </joint>
  <link name="omni_wheel_3">
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.076" length="0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.076" length="0.05"/></geometry>
    </collision>
    <inertial>
      <mass value="1.5"/>
      <inertia ixx="0.0043" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0025"/>
    </inertial>
  </link>

  <joint name="arm_mount_joint" type="fixed">
    <parent link="base_link"/>
    <child link="iiwa_link_0"/>
    <origin xyz="0.10 0 0.45" rpy="0 0 0"/>
  </joint>
<!-- the arm, from urdf/iiwa7.urdf: -->

<!-- (iiwa7.urdf) 
  KUKA LBR iiwa 7 R800 as the Denavit-Hartenberg chain of seed 004 (Table 1, eq. 1-2):
      A_i(q_i) = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
      d     = 340, 0, 400, 0, 400, 0, 126 mm;  a = 0
      alpha = -pi/2, pi/2, pi/2, -pi/2, -pi/2, pi/2, 0
  (checked against Table 1 of the seed: identical; eq. (1) is exactly Rz Tz Tx Rx.)

  Frame layout (the error-frame code relies on it):
    * iiwa_joint_1 origin = identity, so iiwa_link_1 = Rz(q1) in the root iiwa_link_0;
    * iiwa_joint_{i+1} origin = Tz(d_i) Tx(a_i) Rx(alpha_i), i.e. xyz="a_i 0 d_i" rpy="alpha_i 0 0"
      (a URDF origin is Trans(xyz) * R(rpy), and Tz(d) Tx(a) = Trans(a, 0, d));
    * fixed iiwa_joint_flange: iiwa_link_7 -> flange with origin Tz(d_7) = xyz "0 0 0.126".
  Hence iiwa_link_i = A_1 ... A_{i-1} Rz(q_i): the frame of link i sits at the origin of DH frame
  i-1 and turns with q_i; DH frame i is the frame of joint i+1 at q_{i+1} = 0; flange = DH frame 7.
  All joint axes are z of their own frame. At q = 0 the arm stands straight up (flange at z = 1.266 m).

  Limits: +-170, 120, 170, 120, 170, 120, 175 deg; effort 176, 176, 110, 110, 110, 40, 40 N m and
  velocity 98, 98, 100, 130, 140, 180, 180 deg/s (KUKA LBR iiwa 7 R800 data sheet), written in rad
  and rad/s.

  Inertial data: IFL-CAMP/iiwa_stack, iiwa_description/urdf/iiwa7.xacro
  (commit 011eb2d2e49a894e264d2da9ef1f8b09fee5a866), links 1-7, 17.5 kg in total (its link_0 of
  5 kg is the fixed base and is left out: it never loads a joint). In that model the joint axes
  at q = 0 are the same lines with the same directions as here (world z, y, z, -y, z, y, z) and the
  zero pose is the same (straight up), so each of its link frames is rigidly attached to the link
  frame used here by a constant transform C_i = (DH link_i at q=0)^-1 * (iiwa_stack link_i at q=0),
  valid for every q. With C_i = (R_i, p_i):
      com_here = R_i com_pub + p_i,     I_here = R_i I_pub R_i^T   (about the COM).
  Every R_i is the identity or Rz(pi) (a half turn about the joint axis), so the diagonal inertia
  stays diagonal with the same entries and only the x, y of the COM change sign. The constant C_i
  (translation; rotation), the published COM and the published diagonal inertia are:
    link 1: C = (0 0 0.15; identity)  com_pub = (0 -0.03 0.12)  I_pub = diag(0.1 0.09 0.02)
    link 2: C = (0 0 0; Rz(pi))  com_pub = (0.0003 0.059 0.042)  I_pub = diag(0.05 0.018 0.044)
    link 3: C = (0 0 0.21; identity)  com_pub = (0 0.03 0.13)  I_pub = diag(0.08 0.075 0.01)
    link 4: C = (0 0 0; identity)  com_pub = (0 0.067 0.034)  I_pub = diag(0.03 0.01 0.029)
    link 5: C = (0 0 0.21; Rz(pi))  com_pub = (0.0001 0.021 0.076)  I_pub = diag(0.02 0.018 0.005)
    link 6: C = (0 0 -0.0607; Rz(pi))  com_pub = (0 0.0006 0.0004)  I_pub = diag(0.005 0.0036 0.0047)
    link 7: C = (0 0 0.081; identity)  com_pub = (0 0 0.02)  I_pub = diag(0.001 0.001 0.001)
  tests/test_iiwa_urdf.py rebuilds the published chain in its own frames and checks that both
  models give the same gravity torques for random q.

  Visuals are primitives (cylinder for the base housing 0-0.15 m and along each link with d_i > 0, sphere at each joint housing
  with d_i = 0).

  Collision geometry (what `manipcal plan` checks for self-collision) is a separate envelope of
  the real arm's housings, sized from the outer dimensions of the LBR iiwa 7 R800 (KUKA's
  specification drawing: a base of about 200 mm diameter and 150 mm high, link housings of about
  150 mm diameter at the shoulder, 130-140 mm at the elbow, 120-130 mm at the wrist, a 90 mm
  flange), radii rounded up: a cylinder for the base (r 0.10 m, z 0-0.15), a sphere on each
  joint-housing link (r 0.075 / 0.07 / 0.065 at joints 2, 4, 6), a cylinder along links 1, 3
  and 5 (r 0.075 / 0.065 / 0.06) and the flange (r 0.045, its last 52 mm). Links 3 and 5 stop
  0.15 m short of the joint they turn about: the real housings taper there, so the elbow can
  fold to its 120 deg limit (cylinders reaching the joint would report a collision there that
  the arm does not have). The shapes are an approximation, not a CAD envelope.
-->

  <material name="orange"><color rgba="1.0 0.42 0.04 1.0"/></material>
  <material name="grey"><color rgba="0.4 0.4 0.4 1.0"/></material>
  <link name="iiwa_link_0">
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.15"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.15"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="176" velocity="1.710422666954443"/>
  </joint>
  <link name="iiwa_link_1">
    <inertial>
      <origin xyz="0 -0.03 0.27" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.09" iyz="0" izz="0.02"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.245" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.19"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.22" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.12"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 0 0.34" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="176" velocity="1.710422666954443"/>
  </joint>
  <link name="iiwa_link_2">
    <inertial>
      <origin xyz="-0.0003 -0.059 0.042" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.044"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.075"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="110" velocity="1.7453292519943295"/>
  </joint>
  <link name="iiwa_link_3">
    <inertial>
      <origin xyz="0 0.03 0.34" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.08" ixy="0" ixz="0" iyy="0.075" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.4"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.15"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0 0.4" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="110" velocity="2.2689280275926285"/>
  </joint>
  <link name="iiwa_link_4">
    <inertial>
      <origin xyz="0 0.067 0.034" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.029"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="110" velocity="2.443460952792061"/>
  </joint>
  <link name="iiwa_link_5">
    <inertial>
      <origin xyz="-0.0001 -0.021 0.286" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.4"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 0 0.4" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="40" velocity="3.141592653589793"/>
  </joint>
  <link name="iiwa_link_6">
    <inertial>
      <origin xyz="0 -0.0006 -0.0603" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.0036" iyz="0" izz="0.0047"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261909900763" upper="3.0543261909900763" effort="40" velocity="3.141592653589793"/>
  </joint>
  <link name="iiwa_link_7">
    <inertial>
      <origin xyz="0 0 0.101" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.063" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.126"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.052"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_flange" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.126" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>
</robot>
