# Published nominal kinematics of the UR5: Universal Robots' DH parameters
# d1 0.089159, a2 -0.425, a3 -0.39225, d4 0.10915, d5 0.09465, d6 0.0823 m; alpha pi/2, 0, 0, pi/2, -pi/2, 0 rad.
# Written by manipcal in the layout of the Universal Robots ROS 2 description's
# config/ur5/default_kinematics.yaml (ur_calibration's layout; BSD-3-Clause, see
# UR_KINEMATICS_LICENSE.md beside this file). Entry i is the origin of joint i,
# Tx(a) Rx(alpha) of joint i-1 then Tz(d) of joint i; angles compose as Rx(roll) Ry(pitch) Rz(yaw).
# The hash is manipcal's (of these values), not a controller's.
kinematics:
  shoulder:
    x: 0.0
    y: 0.0
    z: 0.089159
    roll: 0.0
    pitch: 0.0
    yaw: 0.0
  upper_arm:
    x: 0.0
    y: 0.0
    z: 0.0
    roll: 1.5707963267948966
    pitch: 0.0
    yaw: 0.0
  forearm:
    x: -0.425
    y: 0.0
    z: 0.0
    roll: 0.0
    pitch: 0.0
    yaw: 0.0
  wrist_1:
    x: -0.39225
    y: 0.0
    z: 0.10915
    roll: 0.0
    pitch: 0.0
    yaw: 0.0
  wrist_2:
    x: 0.0
    y: -0.09465
    z: 0.0
    roll: 1.5707963267948966
    pitch: 0.0
    yaw: 0.0
  wrist_3:
    x: 0.0
    y: 0.0823
    z: 0.0
    roll: 1.5707963267948966
    pitch: 3.141592653589793
    yaw: 3.141592653589793
  hash: calib_16975595110583703623
