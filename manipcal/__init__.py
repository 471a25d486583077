"""manipcal: calibrate robots from measured data.

Show what the nominal model gets wrong, name the cause, extend the model with it and measure the
gain on held-out data. Public API::

    result = manipcal.calibrate("tracker.csv", "iiwa7")   # or a URDF path, "ur10", "panda", ...
    result.selected, result.findings, result.decisions   # what was fitted, found, decided
    result.write("out/")                               # report.*, calibration.json, plots
    robot = manipcal.load_robot("iiwa7")
    robot = manipcal.ur_robot("ur10", "robot_calibration.yaml")   # a UR's factory kinematics file
    data = manipcal.read_tracker_csv("tracker.csv", robot.n_joints, robot.lower, robot.upper)
    result = manipcal.run_calibrate(robot, data, "out/")
    cal = manipcal.load_calibration("out/calibration.json")
    p = cal.predict(q)                                 # (N, 3) [m], tracker frame
    comp = cal.compensate(targets, q_near)             # commands that put the point on targets

Importing manipcal has no side effects (no I/O, no viewer). Progress is logged on the
``manipcal`` loggers (:mod:`logging`; INFO: the steps of a run) and shown only where the
application adds a handler, as the command line does.
"""
import logging

from .arm.calibration import Calibration, load_calibration
from .errors import CalibrationError
from .pipeline.result import Result
from .pipeline.api import calibrate
from .pipeline.run import run_calibrate
from .arm.robot import Robot, load_robot
from .io.tracker import TrackerData, read_tracker_csv, write_tracker_csv
from .io.ur_kinematics import ur_robot

__all__ = ["Calibration", "CalibrationError", "Result", "Robot", "TrackerData", "calibrate", "load_calibration",
           "load_robot", "read_tracker_csv", "run_calibrate", "ur_robot", "write_tracker_csv"]
__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
