"""Trace-based calibration of a wheeled base: least squares on whole runs with ground truth.

Each run gives wheel rotations per sample and the ground-truth pose (motion capture). The
odometry of :func:`manipcal.mobile.model.odometry` is started at the run's ground-truth start pose
(:func:`start_pose`; this aligns the mocap frame with the odometry frame) and compared with the
ground truth.

Two residuals are available:

``"path"`` (default)
    Accumulated pose error ``pose_odo(t_k) - pose_gt(t_k)`` every ``window`` samples. This is
    what the end-point and path metrics measure; the residuals are strongly correlated (errors
    accumulate), which the diagnosis accounts for (see :mod:`manipcal.mobile.diagnose`).
``"end"``
    The pose error of the last sample of each run only: the end-point error that the
    validation reports (:func:`manipcal.mobile.session.validate`), the information UMBmark
    uses. ``window`` is ignored.
``"segment"``
    Relative displacement over consecutive windows of ``window`` samples, expressed in the
    frame of the window's start pose, odometry against ground truth:
    ``R(theta_k)^T (p_{k+W} - p_k)`` and ``theta_{k+W} - theta_k``. Errors do not accumulate
    from window to window, so the residuals are closer to independent.

Heading enters as ``heading_weight * dtheta`` [m]: a heading error dtheta over a distance d
moves the end point by about d dtheta; in ``"path"`` mode the heading error is already felt by
every later position residual, so it only needs a small weight of its own.

**The problem.** :class:`TraceProblem` states the fit in the contract arms and bases share
(:mod:`manipcal.core.problem`: parameter space, residual and Jacobian, CV groups, identifiability
priority); a run is a CV group. :func:`calibrate_trace` is :func:`manipcal.core.problem.identify` and
:func:`manipcal.core.problem.fit` on it. The odometry matrix and its Jacobian
(:func:`manipcal.mobile.model.odometry_matrix`, read off the planar Pinocchio model) are computed
once per parameter vector for all runs, and the trajectories' derivatives are carried only along
the problem's parameters.

**Where the defaults come from.** ``MODE = "path"``, ``WINDOW = 20`` (1 s at 20 Hz) and
``HEADING_WEIGHT = 0.1`` m/rad are the residual of :func:`calibrate_trace` and of the base
diagnosis (:mod:`manipcal.mobile.diagnose`) called without one. The first
session picked them on the June validation sessions (calibrate 230620202317, gains on 2042 /
2144 / 2258: 77.8 / 94.3 / 85.5 %), which is tuning on what is reported; a session calibration
no longer uses them: :func:`manipcal.mobile.session.calibrate_session` chooses the heading
weight, the end-point weight and the extra effects (the residual stays the path's:
``tuning.MODES``) by grouped CV of the end-point error on the calibration session's runs alone,
and the diagnosis' heading weight by its own score there (:mod:`manipcal.mobile.tuning`; the
choices and their figures on both months are in docs/base_results.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError
from ..core.identify import Fit
from ..core.problem import fit as fit_problem, identify
from ..core.params import ParamSpace
from . import model as B

__all__ = ["RunData", "runs_from_session", "start_pose", "TraceFit", "physical_mask", "residuals",
           "TraceProblem",
           "calibrate_trace", "run_errors", "summarise_errors", "sync_offsets",
           "SYNC_WARN_SAMPLES"]

#: Defaults, see the module docstring.
MODE = "path"
WINDOW = 20
HEADING_WEIGHT = 0.1


@dataclass(frozen=True)
class RunData:
    """One run ready for calibration.

    Attributes
    ----------
    name : str
        ``"SESSION/run-NN"``.
    dphi : ndarray, shape (T, n) [rad]
        Wheel rotation during each sample.
    pose : ndarray, shape (T, 3) [m, m, rad]
        Ground truth.
    """

    name: str
    dphi: np.ndarray
    pose: np.ndarray


#: At most this many leading samples without a tick are averaged for the start pose.
MAX_STILL = 20


def start_pose(run: RunData) -> np.ndarray:
    """Ground-truth start pose [m, m, rad]: the mean over the leading samples in which no wheel
    has turned yet (at most :data:`MAX_STILL`), else the first sample.

    Averaging the still samples cuts the motion-capture noise of the alignment (the OptiOdom
    files are expressed relative to their first, noisy, sample: the still diff samples scatter
    by ~0.5 mrad in heading), and a heading error at the start rotates the whole run.
    """
    moving = np.flatnonzero(np.any(run.dphi[1:] != 0.0, axis=1))
    n = 1 + (int(moving[0]) if moving.size else len(run.dphi) - 1)
    n = max(1, min(n, MAX_STILL))
    return run.pose[:n].mean(axis=0)


def runs_from_session(session, spec: B.BaseSpec | None = None) -> list[RunData]:
    """Wheel rotations and ground truth of every run of an OptiOdom session.

    The tick conversion uses the session's ``ngear * encRes`` (or ``spec.ticks_per_rad``).
    """
    tpr = spec.ticks_per_rad if spec is not None and spec.ticks_per_rad else session.ticks_per_rad
    return [RunData(f"{session.id}/{r.name}", B.wheel_angles_from_ticks(r.ticks, tpr), r.pose)
            for r in session.runs]


def physical_mask(spec: B.BaseSpec, *, crab: bool = False, omni_mount: bool = False) -> np.ndarray:
    """The physical parameters of a trace calibration, mask over :func:`base.param_space`.

    Every wheel diameter and the wheelbase (centre distance). Then, by drive type:

    * **fixed wheels** (differential): only a common mounting yaw (crab angle: the driving
      direction against the tracked heading) is consistent with the no-slip model; it is
      included only with ``crab=True`` (wheel 1's yaw then moves every wheel's yaw). On the
      OptiOdom diff data it is ~4.5 mrad but fails the diagnosis's jackknife rule (4.0 sigma) at
      3.5 sigma; the tracked-point offset is rejected there too (0.05 sigma, CV worse by 6 %).
    * **omni wheels**: the tracked-point offset ``ref_x, ref_y`` (where the motion-capture
      body sits against the wheels' centre). Per-wheel mounting angles only with
      ``omni_mount=True``. Chosen by leave-one-run-out cross-validation of the end-point error
      on the calibration session omni3/square 221220201934 (11 runs) alone: diameters + centre
      distance + mounting angles 52.4 mm, + offset as well 34.8 mm, diameters + centre distance +
      offset 33.1 mm (the offset comes out at (-28, -33) mm; the diagnosis accepts it at 6.4
      jackknife sigma). Without the offset, the mounting angles (up to 20 mrad) stand in for it
      (seen afterwards on the other square session: 69.2 % gain with them against 81.5 % without). A
      session calibration chooses among these by the same CV (:mod:`manipcal.mobile.tuning`).
    """
    space = B.param_space(spec)
    m = space.mask(["wheel_diameter", "wheelbase"])
    kinds = [w.kind for w in spec.wheels]
    if any(k == "omni" for k in kinds):
        m |= space.mask("reference_offset")
    if omni_mount:
        for i, k in enumerate(kinds, start=1):
            if k == "omni":
                m |= space.mask("wheel_mount_angle", i)
    if crab and all(k == "fixed" for k in kinds):
        m |= space.mask("wheel_mount_angle", 1)
    return m


def _fixed_yaw_tie(spec: B.BaseSpec, mask: np.ndarray) -> np.ndarray:
    """Expansion matrix E (P, k) with x_full = E z: for fixed-wheel bases a single free yaw
    moves every wheel's yaw (common crab angle)."""
    space = B.param_space(spec)
    P = len(space)
    free = np.flatnonzero(mask)
    E = np.zeros((P, len(free)))
    E[free, np.arange(len(free))] = 1.0
    if all(w.kind == "fixed" for w in spec.wheels):
        yaw = space.mask("wheel_mount_angle")
        for j, f in enumerate(free):
            if yaw[f]:
                E[yaw, j] = 1.0
    return E


def _sample_index(n: int, mode: str, window: int):
    """Samples of a run of ``n`` samples that enter its residual: the path / end samples, or the
    segment starts ``a`` and ends ``b`` (module docstring)."""
    if mode in ("path", "end"):
        idx = np.arange(window, n, window) if mode == "path" else np.zeros(0, dtype=int)
        if idx.size == 0 or idx[-1] != n - 1:
            idx = np.append(idx, n - 1)
        return idx
    if mode != "segment":
        raise CalibrationError(f"unknown residual mode {mode!r}; expected 'path', 'end' or 'segment'")
    a = np.arange(0, n - 1, window)
    return a, np.minimum(a + window, n - 1)


def _run_residual(spec, x_full, run: RunData, mode, window, heading_weight, with_jac, matrix=None,
                  end_weight=1.0):
    out = B.odometry(spec, x_full, run.dphi, start_pose(run), with_jac=with_jac, matrix=matrix)
    pose, dpose = out if with_jac else (out, None)
    gt = run.pose
    if mode in ("path", "end"):
        idx = _sample_index(len(gt), mode, window)
        w = np.ones(len(idx))
        w[-1] = end_weight if mode == "path" else 1.0
        e = (pose[idx] - gt[idx]) * w[:, None]
        e[:, 2] *= heading_weight
        r = e.ravel()
        if not with_jac:
            return r, None
        J = dpose[idx] * w[:, None, None]
        J[:, 2] *= heading_weight
        return r, J.reshape(-1, J.shape[-1])
    a, b = _sample_index(len(gt), mode, window)

    def rel(p):
        d = p[b, :2] - p[a, :2]
        c, s = np.cos(p[a, 2]), np.sin(p[a, 2])
        return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1],
                         p[b, 2] - p[a, 2]], axis=1), d, c, s

    rel_o, d, c, s = rel(pose)
    rel_g = rel(gt)[0]
    e = rel_o - rel_g
    e[:, 2] *= heading_weight
    r = e.ravel()
    if not with_jac:
        return r, None
    dd = dpose[b, :2] - dpose[a, :2]                     # (S, 2, P)
    dth = dpose[a, 2]                                    # (S, P)
    c_, s_ = c[:, None], s[:, None]
    j0 = c_ * dd[:, 0] + s_ * dd[:, 1] + (-s * d[:, 0] + c * d[:, 1])[:, None] * dth
    j1 = -s_ * dd[:, 0] + c_ * dd[:, 1] + (-c * d[:, 0] - s * d[:, 1])[:, None] * dth
    j2 = heading_weight * (dpose[b, 2] - dpose[a, 2])
    J = np.stack([j0, j1, j2], axis=1)
    return r, J.reshape(-1, J.shape[-1])


def residuals(spec: B.BaseSpec, x_full: np.ndarray, runs, *, mode: str = MODE,
              window: int = WINDOW, heading_weight: float = HEADING_WEIGHT,
              with_jac: bool = False, tangent: np.ndarray | None = None,
              end_weight: float = 1.0):
    """Stacked residuals [m] (and Jacobian w.r.t. the full parameter vector) over runs.

    Parameters
    ----------
    spec : BaseSpec
    x_full : ndarray, shape (P,)
    runs : list of RunData
    mode, window, heading_weight
        See the module docstring.
    with_jac : bool
    tangent : ndarray, shape (P, k), optional
        With it the Jacobian is ``J @ tangent`` (the derivative along k directions, e.g. the
        fitted parameters), carried through the trajectories on k columns instead of P.
    end_weight : float [1]
        ``"path"`` mode: weight of each run's last residual (its end point) against the others
        (1: the path alone; larger: the end point, which the validation reports, counts more).

    Returns
    -------
    r : ndarray, shape (m,) [m]
    J : ndarray, shape (m, P) (or (m, k) with ``tangent``), only with ``with_jac``
    """
    _check_runs(spec, runs, window)
    _check_end_weight(mode, end_weight)
    matrix = B.odometry_matrix(spec, x_full, with_jac=with_jac)   # once for every run
    if with_jac and tangent is not None:
        matrix = (matrix[0], np.einsum("pin,pk->kin", matrix[1], tangent))
    rs, Js = [], []
    for run in runs:
        r, J = _run_residual(spec, x_full, run, mode, int(window), heading_weight, with_jac, matrix,
                             end_weight)
        rs.append(r)
        Js.append(J)
    r = np.concatenate(rs)
    return (r, np.vstack(Js)) if with_jac else r


def _check_runs(spec: B.BaseSpec, runs, window: int) -> None:
    if int(window) < 1:
        raise CalibrationError(f"window must be >= 1 sample, got {window}")
    for run in runs:
        if run.dphi.shape[1] != spec.n_wheels:
            raise CalibrationError(f"{run.name}: {run.dphi.shape[1]} tick columns, the spec "
                                   f"{spec.name!r} has {spec.n_wheels} wheels")


def _check_end_weight(mode: str, end_weight: float) -> None:
    """``end_weight`` is a finite weight > 0 of the ``"path"`` residual's end sample; the other
    modes have no end sample among path samples to weight (1 there, the default)."""
    w = float(end_weight)
    if not np.isfinite(w) or w <= 0:
        raise CalibrationError(f"end_weight {end_weight}: expected a finite number > 0 (the weight "
                               "of each run's end point among its path residuals)")
    if mode != "path" and w != 1.0:
        raise CalibrationError(f"end_weight {end_weight:g} with {mode!r} residuals: only the 'path' "
                               "residuals weight their end point; expected end_weight 1")


class TraceProblem:
    """The trace fit as a :class:`manipcal.core.problem.Problem`: the residuals of :func:`residuals`
    over whole runs, a run per CV group.

    The problem's parameters are the masked ones of the full space (:func:`base.param_space`),
    moving from a start vector ``x0``: ``x_full = x0 + E z``. ``E`` ties the mounting yaws of a
    fixed-wheel base (one free yaw moves every wheel's: the common crab angle) and, with
    ``hold_mean_diameter``, moves the last masked diameter against the others
    (:func:`calibrate_trace`).

    Parameters
    ----------
    spec : BaseSpec
    runs : list of RunData
    mask : ndarray of bool, shape (P_full,), optional
        Parameters of the problem (default all).
    x0 : ndarray, shape (P_full,), optional
        Start vector (default zero); the parameters outside the mask keep its values.
    mode, window, heading_weight, end_weight
        Residual definition, see the module docstring and :func:`residuals`.
    hold_mean_diameter : bool
        See :func:`calibrate_trace`.

    Attributes
    ----------
    index : ndarray of int, shape (P,)
        The full-space index of each of the problem's parameters.
    """

    def __init__(self, spec: B.BaseSpec, runs, mask: np.ndarray | None = None, *,
                 x0: np.ndarray | None = None, mode: str = MODE, window: int = WINDOW,
                 heading_weight: float = HEADING_WEIGHT, hold_mean_diameter: bool = False,
                 end_weight: float = 1.0):
        _check_runs(spec, runs, window)
        _check_end_weight(mode, end_weight)
        full = B.param_space(spec)
        P = len(full)
        mask = np.ones(P, dtype=bool) if mask is None else np.asarray(mask, dtype=bool).copy()
        held = None
        if hold_mean_diameter:
            dia = np.flatnonzero(mask & full.mask("wheel_diameter"))
            if dia.size >= 2:
                held = dia[-1]
                mask[held] = False
        E = _fixed_yaw_tie(spec, mask)
        if held is not None:
            for j, f in enumerate(np.flatnonzero(mask)):
                if f in dia:   # a diameter
                    E[held, j] = -1.0          # d_i up, the held wheel down: the mean stays
        self.spec, self.runs, self.E = spec, list(runs), E
        self.x0 = np.zeros(P) if x0 is None else np.asarray(x0, dtype=float).copy()
        self.index = np.flatnonzero(mask)
        self.kw = dict(mode=mode, window=int(window), heading_weight=heading_weight,
                       end_weight=end_weight)
        self._space = full.subset(mask)

    def space(self) -> ParamSpace:
        return self._space

    def x_full(self, z: np.ndarray) -> np.ndarray:
        """The full error vector (P_full,) of the problem's parameters ``z`` (P,)."""
        return self.x0 + self.E @ np.asarray(z, dtype=float)

    def evaluate(self, z: np.ndarray, jacobian: bool = True):
        """Residual (m,) [m] of :func:`residuals` at ``x_full(z)`` and its Jacobian (m, P)."""
        if not jacobian:
            return residuals(self.spec, self.x_full(z), self.runs, **self.kw), None
        return residuals(self.spec, self.x_full(z), self.runs, with_jac=True, tangent=self.E, **self.kw)

    def cv_groups(self) -> np.ndarray:
        """The run of every residual row, shape (m,) int, 0 .. n_runs - 1 (three rows per residual
        sample, in the order of :meth:`evaluate`)."""
        mode, window = self.kw["mode"], self.kw["window"]
        sizes = []
        for run in self.runs:
            idx = _sample_index(len(run.pose), mode, window)
            sizes.append(3 * len(idx[0] if mode == "segment" else idx))
        return np.repeat(np.arange(len(self.runs)), sizes)

    def groups(self) -> list[np.ndarray]:
        """One group: a base's trace has no set-up parameter to keep before the effects (the
        start pose is the ground truth's, :func:`start_pose`)."""
        return [np.arange(len(self._space))]


@dataclass(frozen=True)
class TraceFit:
    """Result of :func:`calibrate_trace`.

    Attributes
    ----------
    spec : BaseSpec
        The nominal spec the parameters are deviations from.
    space : ParamSpace
        The fitted (identifiable) parameters.
    x : ndarray, shape (k,)
        Their estimates (deviations from nominal, SI units).
    std : ndarray, shape (k,)
        Standard deviations from the Gauss-Newton covariance.
    x_full : ndarray, shape (P,)
        The full error vector (ties expanded).
    eliminated : list of str
        Requested parameters the data could not determine (held at zero).
    fit : Fit
    """

    spec: B.BaseSpec
    space: ParamSpace
    x: np.ndarray
    std: np.ndarray
    x_full: np.ndarray
    eliminated: list
    fit: Fit

    @property
    def calibrated(self) -> B.BaseSpec:
        """The spec with the estimates folded in (absolute geometry)."""
        return B.apply(self.spec, self.x_full)

    def as_dict(self) -> dict:
        return {n: {"value": float(v), "std": float(s), "unit": p.unit}
                for n, v, s, p in zip(self.space.names, self.x, self.std, self.space.params)}


def calibrate_trace(runs, spec: B.BaseSpec, mask: np.ndarray | None = None, *,
                    x_fixed: np.ndarray | None = None, mode: str = MODE,
                    window: int = WINDOW, heading_weight: float = HEADING_WEIGHT,
                    hold_mean_diameter: bool = False, end_weight: float = 1.0) -> TraceFit:
    """Fit error parameters to whole runs by Levenberg-Marquardt.

    Parameters
    ----------
    runs : list of RunData
    spec : BaseSpec
        Nominal geometry (start of the fit).
    mask : ndarray of bool, shape (P,), optional
        Parameters to fit; default :func:`physical_mask`. Parameters the data cannot determine
        (pivoted QR of the Jacobian at the start, :func:`manipcal.core.identify.identifiability`)
        are held at their start value and reported in ``eliminated``.
    x_fixed : ndarray, shape (P,), optional
        Start vector (default zero): the parameters not fitted keep these values, the fitted
        ones start from them.
    mode, window, heading_weight, end_weight
        Residual definition, see the module docstring and :func:`residuals`.
    hold_mean_diameter : bool
        Keep the mean of the fitted wheel diameters at its start value, as UMBmark does: the
        last fitted diameter moves against the others and is not reported in ``space``. The end
        point of a closed run (a square, a circle) does not see a common scale of the diameters
        and the wheel positions (the scaled path closes the same), so an end-point fit leaves
        that direction to the noise (on simulated closed runs it drifts by centimetres).

    Returns
    -------
    TraceFit
    """
    prob = TraceProblem(spec, runs, physical_mask(spec) if mask is None else mask, x0=x_fixed, mode=mode,
                        window=window, heading_weight=heading_weight, hold_mean_diameter=hold_mean_diameter,
                        end_weight=end_weight)
    z0 = np.zeros(len(prob.space()))
    ident = identify(prob, z0)
    free = np.isin(np.arange(z0.size), ident.kept)
    z, fit = fit_problem(prob, z0, free, max_nfev=100)
    x_full = prob.x_full(z)
    return TraceFit(spec=spec, space=prob.space().subset(free), x=x_full[prob.index[free]], std=fit.std,
                    x_full=x_full, eliminated=[prob.space().names[i] for i in ident.eliminated], fit=fit)


#: |offset| above which a run's ground truth and ticks are reported as misaligned [samples].
SYNC_WARN_SAMPLES = 1.0


def sync_offsets(spec: B.BaseSpec, x_full: np.ndarray, runs, *, max_lag: float = 10.0,
                 window: int = WINDOW) -> np.ndarray:
    """Per run, the time offset between the ground truth and the ticks [samples].

    For offset ``a`` the odometry (started at :func:`start_pose`) is read at the fractional
    sample ``k + a`` (linear interpolation) and compared with the ground truth of sample ``k``
    every ``window`` samples; ``a`` minimises the squared position error (bounded scalar
    search in ``[-max_lag, max_lag]``). ``a > 0``: the ground truth shows where the odometry
    is ``a`` samples later (the ground truth leads the ticks).

    Misaligned streams bias the path residuals while the robot moves (one 50 ms sample at the
    OptiOdom diff robot's 0.06 m/s is 3 mm, in a spot turn at ~0.3 rad/s 15 mrad), not the end
    points of runs that end at rest. On the OptiOdom diff squares the offsets are per run,
    -2.7 to +1.7 samples (-135 to +85 ms) on 230620202317: the ground truth was resampled onto
    the tick clock run by run. Fitting them as nuisance parameters lowers the leave-one-run-out
    CV of the end-point error (position residuals: 5.61 -> 5.19 mm) but not the transfer to
    the other sessions (docs/base_results.md), so they are reported, not fitted.

    Parameters
    ----------
    spec : BaseSpec
    x_full : ndarray, shape (P,)
        Error parameters of the odometry (e.g. ``TraceFit.x_full``).
    runs : list of RunData
    max_lag : float [samples]
    window : int [samples]

    Returns
    -------
    ndarray, shape (n_runs,) [samples]
    """
    from scipy.optimize import minimize_scalar

    M = B.odometry_matrix(spec, x_full)
    out = []
    for run in runs:
        pose = B.odometry(spec, x_full, run.dphi, start_pose(run), matrix=M)
        n = len(pose)
        k = np.arange(window, n, window)
        if k.size == 0:
            raise CalibrationError(f"{run.name}: {n} samples, too few for a time offset "
                                   f"(window {window})")
        t = np.arange(n, dtype=float)

        def cost(a):
            tq = np.clip(k + a, 0.0, n - 1.0)
            ex = np.interp(tq, t, pose[:, 0]) - run.pose[k, 0]
            ey = np.interp(tq, t, pose[:, 1]) - run.pose[k, 1]
            return float(np.sum(ex ** 2 + ey ** 2))

        # the cost is not convex over many samples (legs repeat): start from the best whole lag
        lags = np.arange(-np.floor(max_lag), np.floor(max_lag) + 1)
        a0 = lags[int(np.argmin([cost(a) for a in lags]))]
        res = minimize_scalar(cost, bounds=(max(a0 - 1, -max_lag), min(a0 + 1, max_lag)),
                              method="bounded", options={"xatol": 1e-3})
        out.append(float(res.x))
    return np.asarray(out)


def run_errors(spec: B.BaseSpec, x_full: np.ndarray, runs) -> list[dict]:
    """Per run: end-point position error [m], heading error [rad] and path RMS [m].

    The odometry starts at :func:`start_pose`.
    """
    M = B.odometry_matrix(spec, x_full)
    out = []
    for run in runs:
        pose = B.odometry(spec, x_full, run.dphi, start_pose(run), matrix=M)
        e = pose - run.pose
        out.append({"run": run.name,
                    "end_m": float(np.hypot(e[-1, 0], e[-1, 1])),
                    "end_heading_rad": float(e[-1, 2]),
                    "path_rms_m": float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))})
    return out


def summarise_errors(errors: list[dict]) -> dict:
    """Mean end-point error and mean path RMS [m] over runs."""
    return {"end_mean_m": float(np.mean([e["end_m"] for e in errors])),
            "end_max_m": float(np.max([e["end_m"] for e in errors])),
            "path_rms_mean_m": float(np.mean([e["path_rms_m"] for e in errors])),
            "n_runs": len(errors)}
