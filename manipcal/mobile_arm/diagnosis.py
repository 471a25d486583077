"""The diagnosis of a mobile manipulator: the arm's ladder and rule over all blocks.

The search is :func:`manipcal.diagnosis.search.diagnose_data` (robust weights, the acceptance rule, the
physical ladder, effects kept unproven, decisions); this module is its data seam
(:class:`MobileData`) for a session (:class:`~manipcal.mobile_arm.problem.MobileProblem`):

* a **pose** is a measured row, scored by its point's distance error;
* the **folds** hold out whole stations (:meth:`MobileData.cv_folds`: leave one station out),
  since a new station is where the user works next; the extrapolation score's regions are the
  arm's (clusters of joint values and gravity torques);
* the ladder climbs from the nominal (registration and tool) to the set-up of the platform: the
  ``mount`` and the odometry (each wheel's ``wheel_diameter``, the ``wheelbase``) in one greedy
  stage, best first; then the arm's geometry; then the physical effects, the arm's compliance
  per joint and the platform's ``base_tilt`` (:meth:`MobileData.setup_stages`,
  :meth:`MobileData.extra_candidates`), tried on the set-up when the geometry is left out
  (``geometry_required = False``: the geometry's 40-odd columns would otherwise be named for
  the share of a tilt they absorb); every step by the one rule of :mod:`manipcal.diagnosis.search`;
* a **slip** of the wheels on the way to a station (:class:`~manipcal.effects.platform.Slip`):
  the odometry between consecutive stations is a chain, so a slip on one segment puts every later
  station off by one rigid motion of the room. :func:`find_slip` fits one such motion per segment
  on top of a diagnosed model; a segment where the stations jump and stay jumped (those before it
  agree with each other, those after it too) is a candidate, and the candidate joins the set-up
  stage of a new diagnosis, to be named or not by the same rule.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..diagnosis.search import Diagnosis, DiagnosisData, diagnose_data
from ..core.identify import levenberg_marquardt
from ..core.problem import identify
from ..effects import Compliance, ErrorFrames, error_frame_names
from ..effects.platform import BaseTilt, Mount, Slip, odometry_blocks
from .problem import MobileArmModel, MobileProblem, Observations

__all__ = ["MobileData", "MobileDiagnosis", "diagnose_session", "fit_mobile", "initial_registration",
           "identifiable_parameters", "full_candidates", "what_the_data_determine", "find_slip", "MOBILE_EFFECTS",
           "SLIP_JUMP_M", "SLIP_STEADY"]

#: Physical effects tried by default on a mobile manipulator: the arm's compliance and the
#: platform's tilt (the two that follow the arm's gravity, the issue's confusion to settle).
MOBILE_EFFECTS = ("compliance", "base_tilt")
#: Smallest jump of the stations at a segment that makes it a slip candidate [m]: 100 times the
#: tracker's 0.01 mm and 10 times what the arm's unnamed effects move a station's points (a few
#: hundredths of a millimetre on the simulated sessions); a smaller slip is left to the CV error.
SLIP_JUMP_M = 1e-3
#: The stations before a slip and those after it must each agree to this share of the jump
#: (a jump that comes back, one station off, is a flagged station, not a slip; a drift that grows
#: along the path is the odometry's).
SLIP_STEADY = 0.2


def initial_registration(model: MobileArmModel, x: np.ndarray, obs: Observations) -> np.ndarray:
    """``x`` with the registration from Kabsch of the predictions (registration at identity) on
    the measured points."""
    from ..arm.model import kabsch
    x = np.array(x, dtype=float)
    x[:6] = 0.0
    p, _ = model.evaluate(x, obs, jacobian=False)
    R, t = kabsch(p, obs.p_meas)
    import pinocchio as pin
    x[:3], x[3:6] = t, pin.log3(R)
    return x


def fit_mobile(model: MobileArmModel, obs: Observations, x0, free=None, row_weight=None, prior=None,
               max_nfev: int = 50) -> np.ndarray:
    """Levenberg-Marquardt on the ``free`` parameters (rows of pose i times ``row_weight[i]``;
    MAP under ``prior``), the others held at ``x0``; returns x (P,)."""
    x0 = np.asarray(x0, dtype=float)
    free = np.ones(x0.size, bool) if free is None else np.asarray(free, bool)
    w = None if row_weight is None else np.asarray(row_weight, float)
    d = prior.weights(free) if prior is not None and prior.active else np.zeros(int(free.sum()))
    rows = np.flatnonzero(d)

    def full(xf):
        x = x0.copy()
        x[free] = xf
        return x

    def residual(xf):
        p, _ = model.evaluate(full(xf), obs, jacobian=False)
        r = p - obs.p_meas
        if w is not None:
            r = r * w[:, None]
        return np.concatenate([r.ravel(), d[rows] * xf[rows]])

    def jacobian(xf):
        _, J = model.evaluate(full(xf), obs)
        J = J[:, :, free]
        if w is not None:
            J = J * w[:, None, None]
        Pm = np.zeros((rows.size, xf.size))
        Pm[np.arange(rows.size), rows] = d[rows]
        return np.vstack([J.reshape(-1, xf.size), Pm])

    out = levenberg_marquardt(residual, jacobian, x0[free], max_nfev=max_nfev)
    return full(out.x)


class MobileData(DiagnosisData):
    """A session's measured rows behind the diagnosis's data seam (module docstring).

    Parameters
    ----------
    model : MobileArmModel
        Without effects (the search adds them).
    obs : Observations
    odometry : tuple of str
        Wheel effect names tried as odometry blocks.
    slips : sequence of Slip
        Slip candidates (:func:`find_slip`), tried in the set-up stage.
    """

    def __init__(self, model: MobileArmModel, obs: Observations, odometry=("wheel_diameter", "wheelbase"), slips=()):
        self.model0, self.obs = model, obs
        self.slips = tuple(slips)
        self.robot = model.robot
        self.poses = obs.poses
        self.per_pose = 3
        self.geometry_required = False
        self.odometry = tuple(odometry)
        K = int(obs.station.max()) + 1
        self.fold_text = f"leave one station out ({K} stations, {obs.n} poses)"

    def nominal(self):
        x0 = initial_registration(self.model0, np.zeros(len(self.model0.space())), self.obs)
        x0 = fit_mobile(self.model0, self.obs, x0)
        return self.model0, x0, np.ones(len(x0), dtype=bool)

    def setup_stages(self, nominal):
        # one stage: the mount and the odometry compete, the best first (a wheel-diameter error
        # tried after a mount would leave the mount named for the share of it the mount absorbs:
        # simulated TIAGo, 0.5 % wheel 1, mount "named" at 112 mm when tried first)
        return [[Mount(), *odometry_blocks(self.model0.mm.spec, self.odometry), *self.slips]]

    def extra_candidates(self, cur, present):
        return [] if "base_tilt" in present else [BaseTilt()]

    def cv_folds(self, k, seed):
        return self.obs.station.copy()

    def linear(self, model, x):
        p, J = model.evaluate(x, self.obs)
        return p - self.obs.p_meas, J, None, None

    def fit(self, model, x0, free, row_weight, prior):
        return fit_mobile(model, self.obs, x0, free, row_weight, prior)

    def distances(self, model, x):
        p, _ = model.evaluate(x, self.obs, jacobian=False)
        return np.linalg.norm(p - self.obs.p_meas, axis=1)


@dataclass
class MobileDiagnosis:
    """Result of :func:`diagnose_session`.

    Attributes
    ----------
    diagnosis : Diagnosis
    model : MobileArmModel
        The selected model.
    x : ndarray
        Its fit on all the (training) rows.
    """

    diagnosis: Diagnosis
    model: MobileArmModel
    x: np.ndarray

    @property
    def named(self) -> list[str]:
        """Labels of the effects named (proven by the rule)."""
        return [d["effect"] for d in self.diagnosis.decisions if d["status"] == "named"]


def diagnose_session(model: MobileArmModel, obs: Observations, *, effects=MOBILE_EFFECTS, seed: int = 0,
                     slips=(), **kwargs) -> MobileDiagnosis:
    """The diagnosis of :mod:`manipcal.diagnosis.search` on a session's rows (module docstring).

    Parameters
    ----------
    model : MobileArmModel
        Without effects.
    obs : Observations
    effects : tuple of str
        Physical effects tried (:data:`MOBILE_EFFECTS`).
    slips : sequence of Slip
        Slip candidates tried with the mount and the odometry (:func:`find_slip`).
    **kwargs
        As :func:`manipcal.diagnosis.search.diagnose_data` (``max_rounds``, ``robust``, ``priors``).
    """
    kwargs.setdefault("ripple", False)
    diag = diagnose_data(MobileData(model, obs, slips=slips), effects=tuple(effects), seed=seed, **kwargs)
    sel = diag.selected
    return MobileDiagnosis(diag, sel.model, sel.x)


def identifiable_parameters(model: MobileArmModel, x: np.ndarray, obs) -> dict:
    """Which parameters of ``model`` the data of ``obs`` determine at ``x``.

    Returns
    -------
    dict
        ``determined`` and ``not_determined`` (names), ``folds_into`` (each undetermined
        parameter: the determined ones it acts as, with their factors), ``ratios`` (the pivoted
        QR's |R_kk| per parameter: ~1e-15 for an exact redundancy).
    """
    ident = identify(MobileProblem(model, obs), x)
    names = model.space().names
    return {"determined": [names[i] for i in sorted(ident.kept)],
            "not_determined": ident.eliminated_names(),
            "folds_into": ident.folds_into(atol=1e-3),
            "ratios": {n: float(r) for n, r in zip(names, ident.ratios)}}


def full_candidates(mm, obs) -> list:
    """Every block the diagnosis may try on ``mm``: mount, each wheel's diameter and the
    wheelbase, the arm's full error frames, the base tilt, each arm joint's compliance."""
    comps = tuple(error_frame_names(mm.n_joints))
    return [Mount(), *odometry_blocks(mm.spec), ErrorFrames(comps), BaseTilt(),
            *[Compliance(j).prepare(mm.robot, obs.poses) for j in range(1, mm.n_joints + 1)]]


def what_the_data_determine(mm, obs, x_fit=None) -> dict:
    """:func:`identifiable_parameters` of the full candidate model (:func:`full_candidates`) on
    ``obs``, at the nominal fit of registration and tool (``x_fit``: a fitted model's
    registration and tool, else fitted here), with each undetermined parameter's equivalents: the
    determined ones it folds into with a factor within 5 % of +-1 (``acts_as``)."""
    full = MobileArmModel(mm, tuple(full_candidates(mm, obs)))
    x = np.zeros(len(full.space()))
    if x_fit is not None:
        x[:9] = x_fit[:9]
    else:
        x = initial_registration(full, x, obs)
        free = np.zeros(len(x), bool)
        free[:9] = True
        x = fit_mobile(full, obs, x, free)
    out = identifiable_parameters(full, x, obs)
    out["acts_as"] = {n: sorted(k for k, v in out["folds_into"].get(n, {}).items() if abs(abs(v) - 1.0) < 0.05)
                      for n in out["not_determined"]}
    return out


def _apply_se2(o, xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(o[2]), np.sin(o[2])
    return xy @ np.array([[c, s], [-s, c]]) + o[:2]


def _compose(a, b) -> np.ndarray:
    """The planar rigid motion ``a`` after ``b`` (each ``(dx, dy, theta)``)."""
    return np.array([*_apply_se2(a, np.asarray(b[:2])[None])[0], a[2] + b[2]])


def find_slip(model: MobileArmModel, x: np.ndarray, obs: Observations, spans) -> tuple[Slip | None, list]:
    """The segment where the wheels slipped, if the stations say so (module docstring).

    One :class:`~manipcal.effects.platform.Slip` per segment (stations 2 .. K) is fitted on top
    of ``model`` at ``x`` (its effects held; the registration, the tool and the slips free); the
    motion ``o_k`` of station k is the chain of the slips up to it. Segment s is a candidate when
    ``o_s`` moves station s's points by more than :data:`SLIP_JUMP_M` from ``o_{s-1}``, every
    earlier station's motion is within :data:`SLIP_STEADY` of that jump of ``o_{s-1}`` and every
    later one's of ``o_s`` (distances at each station's points, in the room), and at least one
    station follows it (a jump on the last station alone is a station off, which the flagging
    catches). The largest candidate is returned.

    Parameters
    ----------
    model : MobileArmModel
    x : ndarray
        Its fitted parameters.
    obs : Observations
        Stations 0 .. K-1 in driving order.
    spans : list of (int, int)
        First and last log sample of each station's rest (:class:`~manipcal.mobile_arm.session.Stations`).

    Returns
    -------
    slip : Slip or None
        The candidate, its ``start`` the end of the previous station's rest.
    jumps : list of dict
        Per segment: ``segment`` (1-based station), ``jump_mm``, ``steady`` (the test above).
    """
    K = int(obs.station.max()) + 1
    if K < 3:
        return None, []
    blocks = [Slip(k + 1, spans[k - 1][1]) for k in range(1, K)]
    m2 = model.with_effects((*model.effects, *blocks))
    x2 = np.concatenate([x, np.zeros(3 * len(blocks))])
    free = np.zeros(len(x2), bool)
    free[:model.head_size] = True
    free[len(x):] = True
    x2 = fit_mobile(m2, obs, x2, free)
    # each station's points in the room frame, before any slip moves them
    x0 = x2.copy()
    x0[len(x):] = 0.0
    p, _ = m2.evaluate(x0, obs, jacobian=False)
    import pinocchio as pin
    room = (p - x2[:3]) @ pin.exp3(x2[3:6])
    o = [np.zeros(3)]
    for k in range(1, K):
        o.append(_compose(x2[len(x) + 3 * (k - 1): len(x) + 3 * k], o[-1]))

    def dist(a, b, k):
        xy = room[obs.station == k, :2]
        return float(np.mean(np.linalg.norm(_apply_se2(a, xy) - _apply_se2(b, xy), axis=1)))

    jumps, best = [], None
    for s in range(1, K):
        jump = dist(o[s], o[s - 1], s)
        steady = (s < K - 1 and all(dist(o[k], o[s - 1], k) < SLIP_STEADY * jump for k in range(s))
                  and all(dist(o[k], o[s], k) < SLIP_STEADY * jump for k in range(s + 1, K)))
        jumps.append({"segment": s + 1, "jump_mm": jump * 1e3, "steady": bool(steady)})
        if steady and jump > SLIP_JUMP_M and (best is None or jump > best[1]):
            best = (blocks[s - 1], jump)
    return (best[0] if best else None), jumps
