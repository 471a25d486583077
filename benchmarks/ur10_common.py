"""Shared pieces of the IPA UR10 benchmark and explorations (not library code).

Loading the IPA series straight from /work/shared (through :mod:`manipcal.io.ipa`, no temporary
files), the seeded 300-pose training draw of series C, fitting a model given by effect labels
(``"geometry,compliance@2"``) and scoring it on other pose sets, also on a new tracker station
through :meth:`manipcal.arm.calibration.Calibration.with_station`.
"""
from __future__ import annotations

from benchmarks import bench_common  # noqa: F401,I001  (first: the thread limits)

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from manipcal.arm.calibration import Calibration
from manipcal.effects import Compliance
from manipcal.effects.ripple import Ripple as JointTable  # the library's ripple table

#: Fewest training poses under a table knot's hat on this data (6 equations per knot at least 5x over).
MIN_SUPPORT = 10
from manipcal.effects.effect import Effect, PoseSet
from manipcal.core.params import Param, ParamSpace
from manipcal.arm.fitting import calibrate_model
from manipcal.io.ipa import SERIES_FILES, read_ipa_measurements
from manipcal.pipeline.run import build_effects as pipeline_build_effects, parse_effects, poses_from_data
from manipcal.arm.robot import load_robot
from manipcal.io.tracker import TrackerData, rotation_from_euler_xyz_deg

HERE = Path(__file__).resolve().parent
DATA_DIR = HERE.parents[0] / ".." / "shared" / "data" / "ipa-robot-accuracy"
#: Station of each series: B and C share the tracker set-up (docs/ipa_notes.md).
STATION_OF = {"A": "A", "B": "C", "C": "C", "D": "D"}
#: Size and seed of the training draw of series C (the task's protocol).
N_TRAIN = 300
SEED = 0

#: The ripple tables of the final model: joints, knot spacing [deg] (>= 4 knots per period of the
#: shortest ripple seen, ~16 deg), detrend degree, share of training poses left out at each end
#: of a range (edge knots resting on one or two poses fit noise: 300 mm errors on one draw of
#: five without it).
RIPPLE_JOINTS = (1, 2, 3)
RIPPLE_STEP_DEG = 4.0
RIPPLE_DETREND = 1
RIPPLE_TRIM = 0.01


@dataclass(frozen=True)
class Series:
    """One IPA series: tracker data, its pose set (station index into ``stations``), extras."""

    name: str
    data: TrackerData
    poses: PoseSet
    stations: tuple
    euler_std: np.ndarray | None
    position_std: np.ndarray | None

    @property
    def p(self) -> np.ndarray:
        return self.data.p

    def subset(self, idx) -> "Series":
        return Series(self.name, self.data.subset(idx), self.poses.subset(idx), self.stations,
                      None if self.euler_std is None else self.euler_std[idx],
                      None if self.position_std is None else self.position_std[idx])


def load_series(name: str, data_dir: Path = DATA_DIR, stations: tuple | None = None) -> Series:
    """Read IPA series ``name`` (A-D) into a :class:`Series`.

    The approach directions (for backlash) come from the file order of the whole series, before
    any subset is taken.
    """
    meas = read_ipa_measurements(Path(data_dir) / SERIES_FILES[name])
    n = len(meas)
    euler_deg = np.rad2deg(meas.probe_euler_in_tracker)
    data = TrackerData(q=meas.q, p=meas.probe_position_in_tracker, station=np.full(n, STATION_OF[name]),
                       temp_c=meas.temperature_c,
                       rot=rotation_from_euler_xyz_deg(*euler_deg.T), direction=None,
                       source=str(meas.path), rows=meas.source_rows)
    stations = stations or (STATION_OF[name],)
    poses, stations = poses_from_data(data, stations)
    return Series(name, data, poses, stations, meas.euler_std, meas.position_std)


def train_split(n: int, n_train: int = N_TRAIN, seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    """Seeded random training draw of ``n_train`` of ``n`` poses (sorted) and the rest."""
    rng = np.random.default_rng(seed)
    train = np.sort(rng.choice(n, n_train, replace=False))
    return train, np.setdiff1d(np.arange(n), train)


def build_effects(robot, poses: PoseSet, p_meas: np.ndarray, stations, labels: str | list,
                  error_model: str = "full", rot_meas: np.ndarray | None = None):
    """Nominal fit and the effects of ``labels`` configured on these poses.

    Returns
    -------
    nominal : manipcal.arm.model.ArmModel
    x0 : ndarray
        Nominal fit (registration + tool).
    effects : list of Effect
    """
    if isinstance(labels, str):
        labels = parse_effects(labels, robot.n_joints) if labels else []
    return pipeline_build_effects(robot, poses, p_meas, stations, labels, error_model, rot_meas)


def _is_prepared(e) -> bool:
    return (isinstance(e, Compliance) and e.basis is not None) or (isinstance(e, JointTable) and bool(e.knots))


def fit_labels(robot, poses: PoseSet, p_meas: np.ndarray, stations, labels, extra_effects=(),
               error_model: str = "full", rot_meas: np.ndarray | None = None) -> Calibration:
    """Fit registration + tool + the effects named by ``labels`` (plus ``extra_effects``) on
    these poses; identifiable parameters only (pivoted QR). With ``rot_meas`` (N, 3, 3) the
    measured probe orientations join the fit (the core's weighted log3 residual)."""
    nominal, x0, effects = build_effects(robot, poses, p_meas, stations, labels, error_model, rot_meas)
    effects = list(effects) + [e if _is_prepared(e) else e.prepare(robot, poses) for e in extra_effects]
    if not effects:
        return Calibration(nominal, x0)
    model = nominal.with_effects(effects)
    x, _, _ = calibrate_model(model, poses, p_meas, np.concatenate([x0, np.zeros(len(model.space()) - len(x0))]),
                              rot_meas=rot_meas)
    return Calibration(model, x)


def errors_mm(cal: Calibration, s: Series) -> np.ndarray:
    """Distance errors [mm] of a calibration on a series whose station it knows."""
    st = np.array(s.stations)[s.poses.station]
    p = cal.predict(s.poses.q, station=st, temp_c=s.poses.temp_c, direction=s.poses.direction)
    return np.linalg.norm(p - s.p, axis=1) * 1e3


def new_station_errors_mm(cal: Calibration, s: Series, fit_idx: np.ndarray, test_idx: np.ndarray,
                          name: str = "D") -> np.ndarray:
    """Register ``cal`` to a new station on ``fit_idx`` poses of ``s`` (registration only),
    distance errors [mm] on ``test_idx``."""
    fs, ts = s.subset(fit_idx), s.subset(test_idx)
    cal2 = cal.with_station(name, fs.poses.q, fs.p, temp_c=fs.poses.temp_c, direction=fs.poses.direction)
    p = cal2.predict(ts.poses.q, station=name, temp_c=ts.poses.temp_c, direction=ts.poses.direction)
    return np.linalg.norm(p - ts.p, axis=1) * 1e3


def ur10():
    return load_robot("ur10", "tool0")


def summary(err: np.ndarray) -> dict:
    return {"mean_mm": float(np.mean(err)), "rms_mm": float(np.sqrt(np.mean(err ** 2))),
            "p95_mm": float(np.percentile(err, 95)), "max_mm": float(np.max(err)), "n": int(len(err))}


@dataclass(frozen=True)
class Cyclic(Effect):
    """Cyclic joint-angle error at chosen harmonics of the joint angle (exploration effect).

    dq_j = sum_{k in orders} a_k sin(k q_j) + b_k cos(k q_j), parameters ``cyclic{j}_s{k}``,
    ``cyclic{j}_c{k}`` [rad]. The core ``transmission`` effect has the orders 1..K; on the IPA
    UR10 the cyclic error sits at orders ~10-22 (period 16-36 deg), which 1..K cannot reach
    without dozens of ill-conditioned low orders.
    """

    joint: int
    orders: tuple = (1, 2, 3)
    name = "cyclic"
    kind = "joint"

    def space(self) -> ParamSpace:
        ps = []
        for k in self.orders:
            ps.append(Param(f"cyclic{self.joint}_s{k}", self.name, "rad", self.joint))
            ps.append(Param(f"cyclic{self.joint}_c{k}", self.name, "rad", self.joint))
        return ParamSpace(tuple(ps))

    def joint_map(self, robot, poses: PoseSet) -> np.ndarray:
        qj = poses.q[:, self.joint - 1]
        A = np.zeros((poses.n, robot.n_joints, 2 * len(self.orders)))
        for i, k in enumerate(self.orders):
            A[:, self.joint - 1, 2 * i] = np.sin(k * qj)
            A[:, self.joint - 1, 2 * i + 1] = np.cos(k * qj)
        return A

    def to_json(self):
        return {"effect": self.name, "joint": self.joint, "orders": list(self.orders)}

    @classmethod
    def from_json(cls, d):
        return cls(int(d["joint"]), tuple(int(k) for k in d["orders"]))


def payload_compliance(robot, joint: int, offset_along_tip_z: float = 0.05) -> Compliance:
    """``compliance@joint`` with two torque columns: the URDF's gravity torque and that of a 1 kg
    point mass ``offset_along_tip_z`` [m] along the tip frame's z (the probe, absent from the
    URDF). Parameters: the compliance [rad/(N m)] and compliance x payload mass [rad/(N m) kg]."""
    from manipcal.effects.compliance import urdf_inertial_parameters

    pi = urdf_inertial_parameters(robot)
    M = robot.model.frames[robot.tip_id].placement
    c = M.translation + M.rotation @ np.array([0.0, 0.0, offset_along_tip_z])
    payload = np.zeros_like(pi)
    payload[-10:-6] = [1.0, *c]  # last body: mass, first moment (inertia does not enter gravity)
    return Compliance(joint, "torque", tuple((float(a), float(b)) for a, b in zip(pi, payload)))


def add_ripple_tables(cal: Calibration, poses: PoseSet, p_meas: np.ndarray, joints=RIPPLE_JOINTS,
                      step_deg: float = RIPPLE_STEP_DEG, detrend: int = RIPPLE_DETREND, wrap: bool = False,
                      trim: float = RIPPLE_TRIM) -> Calibration:
    """Second stage: joint-angle ripple tables fitted on the residual of ``cal``, every other
    parameter held, so the tables cannot change what ``cal`` predicts outside their ranges."""
    from manipcal.arm.fitting import fit_model

    tables = [JointTable(j, float(np.deg2rad(step_deg)), detrend, wrap=wrap, trim=trim, min_support=MIN_SUPPORT).prepare(cal.model.robot, poses)
              for j in joints]
    model = cal.model.with_effects(list(cal.model.effects) + tables)
    x0 = np.concatenate([cal.x, np.zeros(len(model.space()) - len(cal.x))])
    free = np.zeros(len(x0), dtype=bool)
    free[len(cal.x):] = True
    x, _ = fit_model(model, poses, p_meas, x0, free)
    return Calibration(model, x)
