"""The Python API: :func:`calibrate` on a tracker or a measurement file, one :class:`Result`.

A tracker file goes to :func:`manipcal.pipeline.run.calibrate_tracker`, a measurement file
(several markers, plane or socket contacts) to
:func:`manipcal.pipeline.measure.calibrate_measurements`; both return the same
:class:`~manipcal.pipeline.result.Result`, whose report has the same keys (the measurement run's
kinds besides).
"""
from __future__ import annotations

from ..errors import CalibrationError
from ..io.tracker import TrackerData
from .measure import calibrate_measurements
from .result import Result
from .run import calibrate_tracker

__all__ = ["calibrate"]


def calibrate(data, robot="iiwa7", *, tip: str | None = None, kinematics=None, effects: str | None = None,
              seed: int = 0, test_fraction: float | None = None, error_model: str = "full",
              orientation: bool | None = None, **measure) -> Result:
    """Diagnose and calibrate a robot from a tracker or measurement file: the Python API of
    ``manipcal calibrate``.

    ::

        result = manipcal.calibrate("tracker.csv", "iiwa7")
        result.selected                 # "geometry + compliance@2"
        result.findings                 # the causes the data prove, with their gains [mm]
        result.calibration.predict(q)   # (N, 3) [m], tracker frame
        result.write("out/")            # report.*, calibration.json, calibrated.urdf, plots

    Parameters
    ----------
    data : str, Path or TrackerData
        A tracker CSV (``q1..qN`` [rad], ``x, y, z`` [mm], optional ``station``, ``temp_c``,
        ``dir1..dirN``), or one read already (:func:`manipcal.read_tracker_csv`); or a
        measurement CSV (several markers ``x1..zK``, ``plane`` or ``socket`` contacts:
        :func:`manipcal.pipeline.measure.calibrate_measurements`).
    robot : str, Path or Robot
        A robot name (``iiwa7``, ``ur10``, ...), a URDF path, or a loaded robot.
    tip : str, optional
        The tip frame (a name or a URDF path only).
    kinematics : str or Path, optional
        A Universal Robots kinematics file as the nominal model (:func:`manipcal.ur_robot`).
    effects, seed, test_fraction, error_model, orientation
        As :func:`manipcal.pipeline.run.calibrate_tracker` takes them (``orientation`` only on a tracker file).
    **measure
        On a measurement CSV only: ``socket_distances``, ``tool0`` [m], ``limit_tol``, ``ripple``
        (:func:`manipcal.pipeline.measure.calibrate_measurements`).

    Returns
    -------
    Result
        Nothing is written until :meth:`Result.write <manipcal.pipeline.result.Result.write>`.

    Raises
    ------
    CalibrationError
        A bad file (named with its row and column); ``orientation`` on a measurement CSV, or a
        measurement option on a tracker file.
    """
    from ..arm.robot import Robot
    from ..io.measurement_csv import is_measurement_csv
    from ..io.tracker import read_tracker_csv
    from ..io.ur_kinematics import nominal_robot

    if not isinstance(robot, Robot):
        robot = nominal_robot(robot, tip, kinematics)
    if not isinstance(data, TrackerData) and is_measurement_csv(data):
        if orientation is not None:
            raise CalibrationError(f"{data}: orientation is for a tracker CSV with rx, ry, rz columns; a measurement "
                                   "CSV has none (markers give the tip's orientation through their offsets)")
        return calibrate_measurements(robot, data, effects=effects, seed=seed, test_fraction=test_fraction,
                                      error_model=error_model, **measure)
    if measure:
        raise CalibrationError(f"{getattr(data, 'source', data)}: {', '.join(sorted(measure))}: options of a "
                               "measurement CSV (several markers, plane or socket contacts); this is a tracker file")
    if not isinstance(data, TrackerData):
        data = read_tracker_csv(data, robot.n_joints, robot.lower, robot.upper, joint_types=robot.joint_types())
    return calibrate_tracker(robot, data, effects=effects, seed=seed, test_fraction=test_fraction,
                             error_model=error_model, orientation=orientation)
