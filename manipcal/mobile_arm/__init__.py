"""A mobile manipulator calibrated as one problem: base odometry, arm mount, base tilt and arm.

Modules: :mod:`.model` (the robot: planar root, wheels, arm), :mod:`.session` (the time-series
CSV, stations, odometry), :mod:`.effects` (mount, odometry blocks, base tilt),
:mod:`.problem` (the joint parameter vector under the shared problem contract),
:mod:`.diagnosis` (the arm's ladder and rule over all blocks, what the data determine),
:mod:`.simulate`, :mod:`.scenarios` (the hidden-effect cases), :mod:`.evidence` (the plots per
named cause), :mod:`.export` (the calibrated URDF), :mod:`.compensate` (world targets -> arm
commands), :mod:`.compare` (the old way against the joint calibration), :mod:`.trials` (the
Sweeper, the speed session), :mod:`.cli` (the commands on session files).
"""
from .model import MOBILE_ROBOTS, MobileManipulator, load_mobile

__all__ = ["MOBILE_ROBOTS", "MobileManipulator", "load_mobile"]
