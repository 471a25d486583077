"""A fitted calibration: an immutable description that predicts and round-trips through JSON."""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model import ArmModel
from ..effects.effect import PoseSet, direction_from_order, effect_from_json
from ..errors import CalibrationError, CalibrationWarning
from ..io.files import write_text_atomic
from .robot import ROBOT_NAMES, load_robot, model_digest
from .stations import station_index, station_indices

#: Version of the ``calibration.json`` layout; bumped on any incompatible change. 2: the
#: ``coverage`` section, transmission ranges and the learned model's input range (clamping);
#: version 1 files still load (joint ranges from ``info``, flexible effects unclamped). 3: the
#: ``uncertainty`` section (noise sigma and the free parameters' covariance factor, for
#: :meth:`Calibration.u95`); older files load without it (no u95).
FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)


@dataclass(frozen=True, eq=False)
class Calibration:
    """Nominal model + effects + fitted parameters.

    Attributes
    ----------
    model : ArmModel
    x : ndarray, shape (P,)
        Parameter values in ``model.space()`` order (SI units: m, rad, rad/(N m), 1/K).
    std : ndarray, shape (P,) or None
        Standard uncertainty of each value (0 for parameters held fixed).
    info : dict
        Free-form provenance (data file, poses used, figures) written with the file.
    learned : object, optional
        A fitted residual model with ``predict(q) -> (N, 3)`` [m, base frame], added on top.
    coverage : dict, optional
        The ranges of the effect drivers over the poses of the fit (:func:`manipcal.arm.coverage.coverage`).
    uncertainty : dict, optional
        ``sigma_m`` [m] (the fit's per-axis noise), ``free`` (indices of the fitted parameters) and
        ``factor`` (F, r) with ``factor @ factor.T`` their covariance
        (:func:`manipcal.arm.uncertainty.fit_uncertainty`); what :meth:`u95` needs.
    """

    model: ArmModel
    x: np.ndarray
    std: np.ndarray | None = None
    info: dict = field(default_factory=dict)
    learned: object | None = None
    coverage: dict | None = None
    uncertainty: dict | None = None

    def poses(self, q, station=None, temp_c=None, direction=None) -> PoseSet:
        """Validate prediction inputs into a :class:`PoseSet` (directions as :meth:`predict` takes them)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n = self.model.robot.n_joints
        if q.ndim != 2 or q.shape[1] != n:
            raise CalibrationError(f"expected joint angles of shape (N, {n}), got {q.shape}")
        # a station by its name or its index (manipcal.arm.stations), one for all poses or one per pose
        idx = np.zeros(len(q), dtype=int) if station is None else station_indices(self.model.stations, station, len(q))
        temp = None if temp_c is None else np.broadcast_to(np.asarray(temp_c, dtype=float), (len(q),))
        need_temp = [e.label for e in self.model.effects if "temp_c" in e.inputs]
        if temp is None and need_temp:
            raise CalibrationError(f"this calibration has {', '.join(need_temp)}, driven by the temperature: "
                                   "give temp_c for every pose")
        return PoseSet(q=q, station=idx, temp_c=temp, direction=self._direction(q, direction))

    def _direction(self, q: np.ndarray, direction) -> np.ndarray | None:
        """Approach directions as ``calibrate`` takes them: given, else from the pose order when
        an effect needs them (backlash), with a :class:`CalibrationWarning` naming the effects."""
        if direction is not None:
            return np.asarray(direction, dtype=float)
        need = [e.label for e in self.model.effects if "direction" in e.inputs]
        if not need:
            return None
        n = self.model.robot.n_joints
        warnings.warn(CalibrationWarning(
            f"{', '.join(need)} of this calibration need{'s' if len(need) == 1 else ''} approach directions "
            f"and none were given (no "
            f"dir1..dir{n} columns): taken from the pose order, the sign of each joint's move from the "
            "previous pose, as calibrate does; give them for the true ones"), stacklevel=4)
        return direction_from_order(q)

    def predict(self, q, station=None, temp_c=None, direction=None, frame: str = "tracker") -> np.ndarray:
        """Predicted measured points, in metres (what :meth:`compensate` takes as targets).

        Parameters
        ----------
        q : ndarray, shape (N, n) [rad; m for a prismatic joint]
        station : str or int, or a sequence of them, optional
            Tracker station of each pose, by name or by index into ``model.stations`` (the first
            station by default).
        temp_c : float or ndarray, shape (N,) [deg C], optional
            Needed when the calibration has a thermal effect.
        direction : ndarray, shape (N, n), optional
            Approach directions (-1/0/1), for backlash. None: taken from the order of the poses
            (:func:`manipcal.effects.effect.direction_from_order`, as ``calibrate`` does without
            ``dir`` columns) with a :class:`~manipcal.errors.CalibrationWarning` when the
            calibration has a backlash effect.
        frame : {"tracker", "base"}

        Returns
        -------
        ndarray, shape (N, 3) [m]
            Metres, as every length of the API (the command line's files are in mm).
        """
        poses = self.poses(q, station, temp_c, direction)
        p, _ = self.model.evaluate(self.x, poses, jacobian=False, frame="base")
        if self.learned is not None:
            p = p + self.learned.predict(poses.q)
        S = len(self.model.stations)
        return self.model.to_frame(p, self.x[: 6 * S].reshape(S, 6), poses.station, frame)

    def u95(self, q, station=None, temp_c=None, direction=None, frame: str = "tracker") -> np.ndarray:
        """Radius around each prediction that holds the measured point with 95 % probability.

        Parameters
        ----------
        q, station, temp_c, direction, frame
            As :meth:`predict`.

        Returns
        -------
        ndarray, shape (N,) [m]
            From the fitted parameters' covariance through the model's Jacobian, the fit's noise
            and, beyond the fitted ranges, what the shaped effects cannot know
            (:mod:`manipcal.arm.uncertainty`).

        Raises
        ------
        CalibrationError
            A calibration without its uncertainty (written before format version 3).
        """
        from .uncertainty import u95

        if self.uncertainty is None:
            raise CalibrationError("this calibration has no uncertainty section (written before calibration "
                                   f"format {FORMAT_VERSION}): calibrate again for u95")
        return u95(self, self.poses(q, station, temp_c, direction), frame)

    def outside_range(self, q) -> np.ndarray | None:
        """Which poses leave the joint ranges the calibration was fitted on.

        Parameters
        ----------
        q : ndarray, shape (N, n) [rad]

        Returns
        -------
        ndarray of bool, shape (N, n), or None
            True where a joint is outside ``info["joint_range_rad"]`` (written by
            ``manipcal calibrate``); None for a calibration without it. Geometry and compliance
            are physical and carry over; a ripple table corrects nothing there, transmission
            harmonics and a learned residual are held at their values at the range's end.
            :meth:`coverage_report` checks every driver (gravity torques, temperature too).
        """
        rng = self.info.get("joint_range_rad")
        if rng is None:
            return None
        rng = np.asarray(rng, dtype=float)
        q = np.atleast_2d(np.asarray(q, dtype=float))
        return (q < rng[:, 0]) | (q > rng[:, 1])

    def coverage_report(self, q, temp_c=None):
        """Which poses leave the ranges the calibration was fitted on, driver by driver.

        Parameters
        ----------
        q : ndarray, shape (N, n) [rad, or m for a prismatic joint]
        temp_c : float or ndarray, shape (N,) [deg C], optional
            Without it the temperature is not checked.

        Returns
        -------
        CoverageCheck or None
            Per pose and driver (joint values, URDF gravity torques of the joints that carry
            gravity, temperature) the value and how far it is outside the fitted range, with the
            effects each driver concerns (:mod:`manipcal.arm.coverage`). A calibration written
            before the coverage section has joint ranges only; None when it has neither.
        """
        from .coverage import joint_coverage, outside

        cov = self.coverage
        if cov is None:
            rng = self.info.get("joint_range_rad")
            if rng is None:
                return None
            cov = joint_coverage(self.model.robot, rng)
        return outside(cov, self.model.robot, q, temp_c, self.model.effects, self.learned is not None)

    def point_predictor(self, station: str | int | None = None, frame: str = "tracker"):
        """A predictor of one pose per call with the fitted geometry baked into a Pinocchio model.

        Parameters
        ----------
        station : str or int, optional
            Tracker station, by name or by index into ``model.stations`` (default: the first).
        frame : {"tracker", "base"}

        Returns
        -------
        PointPredictor
            ``predictor(q)`` with q of shape (n,) [rad] returns the point, shape (3,) [m],
            equal to ``predict(q[None], station, frame=frame)[0]``
            (:mod:`manipcal.arm.predictor`).
        """
        from .predictor import PointPredictor

        if station is not None:
            station = self.model.stations[station_index(self.model.stations, station)]
        return PointPredictor(self, station, frame)

    def compensate(self, targets, q_near=None, **kw):
        """Joint commands that put the calibrated point on each target (:mod:`manipcal.arm.compensate`).

        Parameters
        ----------
        targets : ndarray, shape (N, 3) [m]
            Target points in metres, as :meth:`predict` returns them (tracker frame of
            ``station`` by default; ``frame="base"``). Targets that are all farther from the
            robot than any arm reaches are refused as millimetres
            (:data:`manipcal.arm.compensate.MILLIMETRE_SUSPECT_M`).
        q_near : ndarray, shape (N, n) [rad; m for a prismatic joint], optional
            Nominal commands to stay closest to: redundancy and IK branch.
        **kw
            ``rotation`` (N, 3, 3) full-pose targets, ``station``, ``frame``, ``temp_c``,
            ``direction``, ``fixed`` ({joint: value}), ``tolerance_m``, ``max_iter``, ``seed``:
            see :func:`manipcal.arm.compensate.compensate`.

        Returns
        -------
        Compensation
            Commands ``q`` (N, n), the residual the calibrated model predicts, ``status`` per
            target (``ok``, ``limit``, ``unreachable``).
        """
        from .compensate import compensate

        return compensate(self, targets, q_near, **kw)

    def with_station(self, name: str, q, p_meas, temp_c=None, direction=None) -> "Calibration":
        """The same robot seen from a new tracker station: only that station's registration is fitted.

        Parameters
        ----------
        name : str
            New station name (not already in the calibration).
        q : ndarray, shape (N, n) [rad]
        p_meas : ndarray, shape (N, 3) [m]
            Measured points in the new station's frame (N >= 3).

        Returns
        -------
        Calibration
            With the registration block of ``name`` appended; every other value unchanged.
        """
        from .fitting import fit_model, initial_registration

        if name in self.model.stations:
            raise CalibrationError(f"station {name!r} is already in this calibration")
        S = len(self.model.stations)
        model = ArmModel(self.model.robot, self.model.stations + (name,), self.model.effects, self.model.orientation)
        x = np.concatenate([self.x[: 6 * S], np.zeros(6), self.x[6 * S:]])
        q = np.atleast_2d(np.asarray(q, dtype=float))
        poses = PoseSet(q=q, station=np.full(len(q), S),
                        temp_c=None if temp_c is None else np.asarray(temp_c, dtype=float),
                        direction=self._direction(q, direction))
        p_meas = np.asarray(p_meas, dtype=float)
        # Kabsch on the calibrated base-frame predictions, then LM on the 6 registration values
        p_base, _ = model.evaluate(x, poses, jacobian=False, frame="base")
        x = initial_registration(model, poses, p_meas, x, stations=[S], p_base=p_base)
        free = np.zeros(len(x), dtype=bool)
        free[6 * S: 6 * S + 6] = True
        x, fit = fit_model(model, poses, p_meas, x, free)
        std = None
        if self.std is not None:
            std = np.concatenate([self.std[: 6 * S], fit.std, self.std[6 * S:]])
        unc = None
        if self.uncertainty is not None:   # the new station's 6 values slot in after the others' registrations
            u = self.uncertainty
            free = np.asarray(u["free"])
            unc = dict(u, free=np.where(free >= 6 * S, free + 6, free))
        return Calibration(model, x, std, dict(self.info), self.learned, self.coverage, unc)

    def values(self) -> dict[str, float]:
        return self.model.space().as_dict(self.x)

    def to_json(self) -> dict:
        sp = self.model.space()
        std = self.std if self.std is not None else np.zeros(len(sp))
        robot = self.model.robot
        out = {
            "format": "manipcal-calibration",
            "version": FORMAT_VERSION,
            "robot": {"urdf": robot.source_name, "urdf_path": str(Path(robot.urdf_path).resolve()),
                      "tip": robot.tip, "joints": list(robot.joint_names), "model_sha256": model_digest(robot),
                      # the UR kinematics file's entries themselves: the nominal without the file
                      **({"kinematics": robot.kinematics.to_json()} if robot.kinematics is not None else {})},
            "stations": list(self.model.stations),
            "orientation": self.model.orientation,
            "effects": [e.to_json() for e in self.model.effects],
            "parameters": [
                {"name": p.name, "effect": p.effect, "unit": p.unit, "joint": p.joint,
                 "value": float(v), "std": float(s)}
                for p, v, s in zip(sp, self.x, std)
            ],
            "info": self.info,
        }
        if self.learned is not None:
            out["learned"] = self.learned.to_json()
        if self.coverage is not None:
            out["coverage"] = self.coverage
        if self.uncertainty is not None:
            u = self.uncertainty
            out["uncertainty"] = {"sigma_m": float(u["sigma_m"]),
                                  **{k: u[k] for k in ("sigma_fit_m", "sigma_cv_m", "prior_scale") if k in u},
                                  "free": [sp.names[i] for i in u["free"]],
                                  "factor": [[float(f"{v:.9g}") for v in row] for row in np.asarray(u["factor"])]}
        return out

    def save(self, path) -> None:
        """Write ``calibration.json`` atomically."""
        write_text_atomic(path, json.dumps(self.to_json(), indent=1) + "\n")


def load_calibration(path) -> Calibration:
    """Read a ``calibration.json`` written by :meth:`Calibration.save`.

    The robot is reloaded from its name (``iiwa7``, ``ur10``), or from the URDF file recorded at
    calibration time (its absolute path, else the file of that name beside ``path``, else the path
    as given then); a UR kinematics nominal from the entries ``calibration.json`` holds (the
    kinematics file is not needed). A file written with the URDF's
    :func:`~manipcal.arm.robot.model_digest` refuses a URDF whose chain or masses differ from it (an
    edited ``robot.urdf``): the parameters correct the URDF as it was.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_bytes().decode("utf-8-sig"))   # a BOM (an editor's) is no part of the JSON
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{path}: cannot read the calibration (not UTF-8 text, byte {exc.start})") from None
    except (OSError, ValueError, RecursionError) as exc:   # ValueError: bad JSON, or an integer of > 4300 digits
        raise CalibrationError(f"{path}: cannot read the calibration ({exc})") from None
    try:
        return _calibration_from_json(d, path)
    except CalibrationError as exc:      # raised below the reader (a model, an effect): say which file
        if str(path) in str(exc):
            raise
        raise CalibrationError(f"{path}: {exc}") from None


def _calibration_from_json(d, path: Path) -> Calibration:
    """The :class:`Calibration` of a parsed ``calibration.json`` (:func:`load_calibration`).

    Parameters
    ----------
    d : object
        The parsed JSON (checked here: a hand-edited file may hold anything).
    path : Path
        The file, named in every error.

    Returns
    -------
    Calibration
    """
    _check_format(d, path)
    chk = _FileChecks(path)
    robot = _robot_from_json(d.get("robot"), path, chk)
    stations = chk.listed("stations", d)
    effects = _effects_from_json(chk.listed("effects", d), robot.n_joints, chk)
    model = ArmModel(robot, tuple(str(s) for s in stations), tuple(effects), bool(d.get("orientation", False)))
    names = model.space().names
    x, std = _parameters_from_json(chk.listed("parameters", d), names, chk)
    learned = None
    if "learned" in d:
        from .learned import learned_from_json
        learned = learned_from_json(d["learned"], robot)
    unc = _uncertainty_from_json(d["uncertainty"], names, chk) if "uncertainty" in d else None
    info = d.get("info", {})
    _check_info(info, robot.n_joints, chk)
    coverage = d.get("coverage")
    if coverage is not None:
        _check_coverage(coverage, robot.n_joints, chk.bad, chk.number)
    cal = Calibration(model, x, std, info, learned, coverage, unc)
    _check_finite_predictions(cal, chk.bad)
    return cal


@dataclass(frozen=True)
class _FileChecks:
    """The checks of the values of one ``calibration.json``, each error naming the file.

    Attributes
    ----------
    path : Path
        The file being read.
    """

    path: Path

    def bad(self, where: str, expected: str) -> CalibrationError:
        """The error for a value at ``where`` that is not ``expected`` (the caller raises it)."""
        return CalibrationError(f"{self.path}: {where}: expected {expected} (a hand-edited or damaged file?)")

    def number(self, value, where: str, finite: bool = True) -> float:
        """A JSON number as a float (NaN and inf pass when not ``finite``: a std or a CV score may be)."""
        try:
            v = float(value)
        except (TypeError, ValueError, OverflowError):    # OverflowError: an integer beyond 1.8e308
            raise self.bad(where, f"a {'finite ' if finite else ''}number, got {value!r}") from None
        if finite and not np.isfinite(v):
            raise self.bad(where, f"a finite number, got {value!r}")
        return v

    def listed(self, key: str, parent: dict, where: str | None = None) -> list:
        """``parent[key]``, which must be a list (``where`` names it in the error; default ``key``)."""
        value = parent.get(key)
        if not isinstance(value, list):
            raise self.bad(where or key, f"a list, got {type(value).__name__}")
        return value


def _check_format(d, path: Path) -> None:
    """Refuse ``d`` unless it is a manipcal calibration of a readable :data:`READABLE_VERSIONS` version."""
    if not isinstance(d, dict) or d.get("format") != "manipcal-calibration":
        raise CalibrationError(f"{path}: not a manipcal calibration file")
    version = d.get("version")
    readable = ", ".join(map(str, READABLE_VERSIONS))
    if not isinstance(version, int) or isinstance(version, bool):   # "3", 3.0, true: not what manipcal writes
        raise CalibrationError(f"{path}: 'version': expected an integer ({readable}), got "
                               + ("no version" if "version" not in d else
                                  f"{version!r} ({type(version).__name__}): a hand-edited file?"))
    if version not in READABLE_VERSIONS:
        raise CalibrationError(f"{path}: calibration format version {version}, this manipcal reads versions "
                               f"{readable}")


def _robot_from_json(rd, path: Path, chk: _FileChecks):
    """The nominal robot of a calibration's ``robot`` section, checked against what was calibrated.

    Parameters
    ----------
    rd : object
        The ``robot`` section: ``urdf`` (a robot name or a path), ``tip``, ``urdf_path``, optional
        ``kinematics`` (a UR nominal), ``model_sha256`` and ``joints``.
    path : Path
        The calibration file (a URDF of the recorded name beside it is found).
    chk : _FileChecks

    Returns
    -------
    Robot
        Refused (:class:`CalibrationError`) when its digest or its joints differ from the file's.
    """
    if not isinstance(rd, dict) or not isinstance(rd.get("urdf"), str):
        raise chk.bad("robot", "{'urdf': NAME or PATH, 'tip': FRAME, ...}")
    for key in ("tip", "urdf_path"):
        if rd.get(key) is not None and not isinstance(rd[key], str):
            raise chk.bad(f"robot, {key!r}", f"a {'frame name' if key == 'tip' else 'path'}, got {rd[key]!r}")
    robot = _load_recorded_robot(rd, path)
    if "model_sha256" in rd and rd["model_sha256"] != model_digest(robot):
        raise CalibrationError(
            f"{path}: robot: the URDF {robot.urdf_path} is not the one this calibration was fitted on: its joints' "
            "placements or axes, or its links' masses or inertias, differ (their SHA-256 is stored in the file's "
            "'robot', 'model_sha256'); the parameters correct the URDF as it was: restore it, or calibrate again "
            "with the edited one")
    if "joints" in rd and not isinstance(rd["joints"], list):
        raise chk.bad("robot, 'joints'", f"a list of joint names, got {rd['joints']!r}")
    if "joints" in rd and list(rd["joints"]) != list(robot.joint_names):
        raise CalibrationError(f"{path}: calibrated on the joints {list(rd['joints'])}, the URDF {rd['urdf']!r} "
                               f"now has {list(robot.joint_names)}: its parameters do not apply")
    return robot


def _load_recorded_robot(rd: dict, path: Path):
    """Load the robot a checked ``robot`` section names (see :func:`load_calibration` for the search).

    Parameters
    ----------
    rd : dict
        The ``robot`` section (``urdf`` a string; ``tip`` and ``urdf_path`` strings or absent).
    path : Path
        The calibration file.

    Returns
    -------
    Robot
    """
    urdf = rd["urdf"]
    if urdf not in ROBOT_NAMES and isinstance(rd.get("urdf_path"), str):
        # the file that was calibrated (a relative --urdf would resolve against today's folder),
        # else the one of that name beside calibration.json (the folder moved with its URDF)
        for candidate in (Path(rd["urdf_path"]), path.parent / Path(rd["urdf_path"]).name):
            if candidate.is_file():
                urdf = str(candidate)
                break
    kin = None
    if rd.get("kinematics") is not None:   # a UR kinematics nominal (manipcal.io.ur_kinematics)
        from ..io.ur_kinematics import ur_kinematics_from_json, ur_robot
        kin = ur_kinematics_from_json(rd["kinematics"], f"{path}: robot.kinematics")
    try:
        return load_robot(urdf, rd.get("tip")) if kin is None else ur_robot(urdf, kin, rd.get("tip"))
    except CalibrationError as first:
        try:
            urdf = rd.get("urdf_path") or rd["urdf"]
            return load_robot(urdf, rd.get("tip")) if kin is None else ur_robot(urdf, kin, rd.get("tip"))
        except CalibrationError as exc:
            raise CalibrationError(f"{path}: robot: {exc if rd.get('urdf_path') else first}") from None


def _effects_from_json(entries: list, n_joints: int, chk: _FileChecks) -> list:
    """The effects of a calibration's ``effects`` list, each of a joint of the robot.

    Parameters
    ----------
    entries : list
        The ``effects`` section.
    n_joints : int
        Joints of the robot (an effect's ``joint`` counts from 1).
    chk : _FileChecks

    Returns
    -------
    list of Effect
    """
    effects = []
    for k, e in enumerate(entries):
        try:
            effects.append(effect_from_json(e))
        except CalibrationError as exc:
            raise CalibrationError(f"{chk.path}: effects[{k}]: {exc}") from None
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError):
            raise chk.bad(f"effects[{k}]", f"an effect as manipcal writes it, got {e!r}") from None
        joint = getattr(effects[-1], "joint", None)
        if isinstance(joint, int) and not 1 <= joint <= n_joints:    # 0 or -1 would index from the end
            raise chk.bad(f"effects[{k}], 'joint'", f"a joint of the robot, 1..{n_joints}, got {joint}")
    return effects


def _parameters_from_json(params: list, names: list, chk: _FileChecks) -> tuple[np.ndarray, np.ndarray]:
    """Values and standard uncertainties of a calibration's ``parameters`` list.

    Parameters
    ----------
    params : list
        The ``parameters`` section: ``{'name', 'value', 'std'}`` per parameter.
    names : list of str
        The model's parameter names, in order (the file's must be the same).
    chk : _FileChecks

    Returns
    -------
    x, std : ndarray, shape (P,)
        SI units (m, rad, rad/(N m), 1/K); a missing std is 0.
    """
    if not all(isinstance(p, dict) and "name" in p for p in params):
        raise chk.bad("parameters", "a list of {'name', 'value', 'std'}")
    stored = [p["name"] for p in params]
    if stored != names:
        raise CalibrationError(f"{chk.path}: parameters do not match the effects; file has {len(stored)}, "
                               f"the model {len(names)}")
    x = np.array([chk.number(p.get("value"), f"parameter {p['name']!r}, 'value'") for p in params])
    std = np.array([chk.number(p.get("std", 0.0), f"parameter {p['name']!r}, 'std'", False) for p in params])
    return x, std


def _uncertainty_from_json(u, names: list, chk: _FileChecks) -> dict:
    """A calibration's ``uncertainty`` section as :class:`Calibration` holds it.

    Parameters
    ----------
    u : object
        The section: ``sigma_m`` [m], ``free`` (parameter names), ``factor`` (rows of numbers),
        optional ``sigma_fit_m``, ``sigma_cv_m`` [m] and ``prior_scale``.
    names : list of str
        The model's parameter names.
    chk : _FileChecks

    Returns
    -------
    dict
        ``sigma_m``, ``free`` (indices into ``names``), ``factor`` (F, r) and the optional keys.
    """
    if not isinstance(u, dict):
        raise chk.bad("uncertainty", "an object")
    free = chk.listed("free", u, "uncertainty, 'free'")
    unknown = [nm for nm in free if nm not in names]
    if unknown:
        raise CalibrationError(f"{chk.path}: uncertainty names unknown parameters {unknown[:3]}")
    try:
        factor = (np.array(u["factor"], dtype=float).reshape(len(free), -1) if free else np.zeros((0, 0)))
    except (KeyError, TypeError, ValueError, OverflowError):
        raise chk.bad("uncertainty, 'factor'", f"{len(free)} rows of numbers") from None
    if not np.all(np.isfinite(factor)):
        raise chk.bad("uncertainty, 'factor'", "finite numbers")
    return {"sigma_m": chk.number(u.get("sigma_m"), "uncertainty, 'sigma_m'", False),
            "free": np.array([names.index(nm) for nm in free], dtype=int), "factor": factor,
            # sigma_cv_m is null when the fit had no CV score (see manipcal.arm.uncertainty)
            **{k: None if u[k] is None else chk.number(u[k], f"uncertainty, {k!r}", False)
               for k in ("sigma_fit_m", "sigma_cv_m", "prior_scale") if k in u}}


def _check_info(info, n_joints: int, chk: _FileChecks) -> None:
    """Refuse a damaged ``info`` section: its joint ranges [rad; m prismatic] and marker offsets [m].

    Parameters
    ----------
    info : object
        The ``info`` section (free-form, but these keys are read back).
    n_joints : int
    chk : _FileChecks
    """
    if not isinstance(info, dict):
        raise chk.bad("info", "an object")
    n = n_joints
    if info.get("joint_range_rad") is not None:
        rng = info["joint_range_rad"]
        if not (isinstance(rng, list) and len(rng) == n and all(isinstance(r, list) and len(r) == 2 for r in rng)):
            raise chk.bad("info, 'joint_range_rad'", f"{n} pairs [min, max] of joint values")
        for j, (lo, hi) in enumerate(rng, start=1):
            if (chk.number(lo, f"info, 'joint_range_rad', joint {j}")
                    > chk.number(hi, f"info, 'joint_range_rad', joint {j}")):
                raise chk.bad(f"info, 'joint_range_rad', joint {j}", f"min <= max, got {[lo, hi]}")
    measure = info.get("measure", {})
    if not isinstance(measure, dict):
        raise chk.bad("info, 'measure'", "an object")
    markers = measure.get("markers", [])
    if not (isinstance(markers, list) and all(isinstance(m, list) and len(m) == 3 for m in markers)):
        raise chk.bad("info, 'measure', 'markers'", "a list of [x, y, z] marker offsets [m]")
    for k, m in enumerate(markers, start=1):
        for v in m:
            chk.number(v, f"info, 'measure', 'markers', marker {k}")


#: Farthest predicted point [m] a calibration may give at its robot's joint limits: a laser tracker
#: measures within some 100 m, so a point 1000 km away is a damaged parameter (1e308 m is finite,
#: and overflows to inf in millimetres).
MAX_POINT_M = 1e6


def _check_finite_predictions(cal: Calibration, bad) -> None:
    """Refuse parameters whose predictions overflow, or land beyond :data:`MAX_POINT_M`, at the
    joint limits and the middle of the range, from every station."""
    robot, S = cal.model.robot, len(cal.model.stations)
    lo, hi = np.nan_to_num(robot.lower, neginf=-np.pi), np.nan_to_num(robot.upper, posinf=np.pi)
    q = np.tile(np.stack([lo, 0.5 * (lo + hi), hi]), (S, 1))
    station = np.repeat(list(cal.model.stations), 3)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = cal.predict(q, station=station, temp_c=20.0, direction=np.zeros_like(q))
    if not np.all(np.abs(p) <= MAX_POINT_M):       # NaN too
        k = int(np.argmax(np.abs(cal.x)))
        raise bad("parameters", f"values that put the points within {MAX_POINT_M:g} m (the largest, "
                                f"{cal.model.space().names[k]!r} = {cal.x[k]:g}, gives a point at "
                                f"{np.nanmax(np.abs(p)):g} m)")


#: Kinds of a coverage driver (:func:`manipcal.arm.coverage.coverage`): those with a joint, and the temperature.
_DRIVER_KINDS = {"joint": True, "gravity_torque": True, "temperature": False}


def _check_coverage(cov, n_joints: int, bad, number) -> None:
    """A ``coverage`` section as :func:`manipcal.arm.coverage.coverage` writes it, or ``bad(...)``."""
    drivers = cov.get("drivers") if isinstance(cov, dict) else None
    if not isinstance(drivers, list):
        raise bad("coverage", "an object with a list of 'drivers'")
    for k, drv in enumerate(drivers):
        where = f"coverage, 'drivers'[{k}]"
        if not isinstance(drv, dict) or not isinstance(drv.get("name"), str) or not isinstance(drv.get("kind"), str) \
                or drv["kind"] not in _DRIVER_KINDS:
            raise bad(where, "{'name', 'kind' (joint, gravity_torque or temperature), 'joint', 'min', 'max'}")
        joint = drv.get("joint")
        if _DRIVER_KINDS[drv["kind"]] and not (isinstance(joint, int) and not isinstance(joint, bool)
                                               and 1 <= joint <= n_joints):
            raise bad(f"{where}, 'joint'", f"a joint of the robot, 1..{n_joints}, got {joint!r}")
        if number(drv.get("min"), f"{where}, 'min'") > number(drv.get("max"), f"{where}, 'max'"):
            raise bad(where, f"min <= max, got {drv.get('min')!r} > {drv.get('max')!r}")


def predicted_points(model: ArmModel, x: np.ndarray, poses: PoseSet, learned=None) -> np.ndarray:
    """Predicted points (N, 3) [m, tracker frame] of a fitted model (and a learned residual model on top).

    Here rather than in :mod:`manipcal.pipeline.run`, so that the report (which the pipeline
    writes) can use it without importing the pipeline back.
    """
    if learned is None:
        return model.evaluate(x, poses, jacobian=False)[0]
    return Calibration(model, x, learned=learned).predict(poses.q, station=np.array(model.stations)[poses.station],
                                                          temp_c=poses.temp_c, direction=poses.direction)
