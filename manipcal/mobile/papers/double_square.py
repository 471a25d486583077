"""Validation on an unseen path: the double square of "Calibration of wheeled mobile robots with
differential drive mechanisms: an experimental approach", Fig. 8 on a simulated base.

The differential-drive paper, Sec. 7 calibrates a robot with UMBmark and with the straight-line
method, then drives an *unseen* path -- lines 1 to 8, a square in one direction followed by a square
in the other, back to the start point O -- ten times and compares the mean radial end error before
and after (eq. 18-19; 73.18 % for UMBmark, 79.62 % for the straight line on its robot).

Here the robot is :mod:`manipcal.mobile.simulate` (its own kinematics, motor pulses,
random wheel slip, motion-capture noise) with a TRUE spec that differs from the nominal one:

1. calibration runs: ``n_calibration`` CW and as many CCW squares of side ``side_m``
   (:func:`manipcal.mobile.papers.sweeper.plan_square`, pulses planned from the nominal spec);
2. every method calibrates the nominal spec on those runs -- ``umbmark``
   (:func:`~manipcal.mobile.papers.procedures.umbmark`), ``straight``
   (:func:`~manipcal.mobile.papers.procedures.straight_line` on the legs cut by
   :func:`~manipcal.mobile.papers.procedures.split_run`, the deviation of
   :data:`manipcal.mobile.session.STRAIGHT_DEVIATION`), ``trace``
   (:func:`~manipcal.mobile.trace.calibrate_trace`);
3. ``n_trials`` double squares (:func:`plan_double_square`) are driven with the same nominal
   pulses; each method's odometry predicts their end points, started at the true start pose
   (:func:`~manipcal.mobile.papers.procedures.end_points`); :func:`manipcal.mobile.metrics.validate`
   gives the radial errors before / after and their statistics.

As on the real sessions, what is validated is the odometry (the end point the robot *believes*
it reached), not a re-planned corrected motion. ``omni`` is not run: the simulator drives a
differential base only, and the procedure of "Localization of redundant robotic systems with wheeled
mobile base: Theory and experiment" needs omni wheels.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import CalibrationError
from .. import metrics as MT
from . import procedures as PR
from .. import session as SS
from .. import trace as T
from ..model import BaseSpec
from ..simulate import NoiseModel, Program, simulate_runs
from .sweeper import plan_square

__all__ = ["plan_double_square", "DIFF_METHODS", "calibrate_simulated", "DoubleSquareResult",
           "double_square_validation"]

#: Methods that apply to a differential drive, in the order they are reported.
DIFF_METHODS = ("umbmark", "straight", "trace")


def plan_double_square(spec: BaseSpec, side_m: float, first: int = 1,
                       name: str = "double_square") -> Program:
    """The differential-drive paper, Fig. 8: a square in direction ``first`` then one in the other, back to O.

    Parameters
    ----------
    spec : BaseSpec
        Nominal differential drive (plans the pulses).
    side_m : float [m]
    first : {+1, -1}
        +1: counter-clockwise first.

    Returns
    -------
    Program
        Eight legs and eight 90-degree spot turns; target ``(0, 0, 0)``.
    """
    a = plan_square(spec, side_m, first)
    b = plan_square(spec, side_m, -first)
    return Program(name, a.moves + b.moves, np.zeros(3), {"side_m": side_m, "first": first})


def calibrate_simulated(runs, nominal: BaseSpec, side_m: float, method: str) -> BaseSpec:
    """Calibrated spec of one method from simulated square runs (CW and CCW).

    Parameters
    ----------
    runs : list of SimRun
    nominal : BaseSpec
    side_m : float [m]
        Square side (UMBmark).
    method : {"umbmark", "straight", "trace"}

    Returns
    -------
    BaseSpec
    """
    if method == "umbmark":
        return PR.umbmark(runs, nominal, side_m).spec
    if method == "straight":
        legs = [g for r in runs for g in PR.split_run(r, nominal) if g.kind == "straight"]
        return PR.straight_line(legs, nominal, deviation=SS.STRAIGHT_DEVIATION).spec
    if method == "trace":
        return T.calibrate_trace(runs, nominal).calibrated
    raise CalibrationError(f"double square: method {method!r} does not apply to a differential "
                           f"drive; expected one of {DIFF_METHODS}")


@dataclass(frozen=True)
class DoubleSquareResult:
    """Result of :func:`double_square_validation`.

    Attributes
    ----------
    validations : dict of str to metrics.Validation
        Per method: radial end errors of the double squares, nominal vs calibrated.
    ideal : metrics.Validation
        The same with the TRUE spec's odometry: what is left is slip and noise.
    specs : dict of str to BaseSpec
        The calibrated specs.
    n_calibration, n_trials : int
        Calibration squares per direction; double squares driven.
    """

    validations: dict
    ideal: object
    specs: dict
    n_calibration: int
    n_trials: int

    def as_dict(self) -> dict:
        """JSON-ready summary, lengths in mm."""
        def one(v):
            return {"improvement_pct": v.improvement_pct,
                    "radial_before_mm": (1e3 * MT.radial_error(v.errors_before_m)).tolist(),
                    "radial_after_mm": (1e3 * MT.radial_error(v.errors_after_m)).tolist(),
                    "stats_before": SS.stats_mm(v.before), "stats_after": SS.stats_mm(v.after)}
        return {"n_calibration_per_direction": self.n_calibration, "n_trials": self.n_trials,
                "methods": {m: one(v) for m, v in self.validations.items()},
                "true_parameters": one(self.ideal),
                "not_run": {"omni": "the simulator drives a differential base; the procedure of "
                                    "\"Localization of redundant robotic systems with wheeled mobile "
                                    "base\" needs omni wheels"}}


def double_square_validation(nominal: BaseSpec, truth: BaseSpec, *, side_m: float = 0.75,
                             n_calibration: int = 5, n_trials: int = 10, seed: int = 0,
                             noise: NoiseModel = NoiseModel(), methods=DIFF_METHODS,
                             **sim_kw) -> DoubleSquareResult:
    """Calibrate a simulated base with each method, then validate on the double square.

    Parameters
    ----------
    nominal : BaseSpec
        What the calibrations start from and what plans the pulses.
    truth : BaseSpec
        The TRUE robot of the simulator (e.g. :func:`manipcal.mobile.simulate.true_spec`).
    side_m : float [m]
        Side of the calibration squares and of each half of the double square (default 0.75 m,
        the side of the June OptiOdom squares, the reference figures of docs/base_results.md;
        ``manipcal base --double-square`` passes the calibration session's own side).
    n_calibration : int
        Calibration squares per direction.
    n_trials : int
        Double squares driven (the differential-drive paper: 10); alternately CCW-first and CW-first.
    seed : int
        Seed of the simulator's generator (calibration and trials draw from one generator).
    noise : NoiseModel
    methods : sequence of str
    **sim_kw
        Passed to :func:`manipcal.mobile.simulate.simulate_run`.

    Returns
    -------
    DoubleSquareResult
    """
    if n_calibration < 1 or n_trials < 2:
        raise CalibrationError(f"double square: needs n_calibration >= 1 and n_trials >= 2, got "
                               f"{n_calibration} and {n_trials}")
    cal_prog = [plan_square(nominal, side_m, d, name=f"square_{k}_{'ccw' if d > 0 else 'cw'}")
                for k in range(n_calibration) for d in (-1, 1)]
    val_prog = [plan_double_square(nominal, side_m, 1 if k % 2 == 0 else -1,
                                   name=f"double_square_{k + 1:02d}") for k in range(n_trials)]
    sims = simulate_runs(cal_prog + val_prog, truth, seed, noise=noise, **sim_kw)
    cal_runs, val_runs = sims[:len(cal_prog)], sims[len(cal_prog):]
    true_end, before = PR.end_points(val_runs, nominal)
    specs, out = {}, {}
    for m in methods:
        specs[m] = calibrate_simulated(cal_runs, nominal, side_m, m)
        out[m] = MT.validate(true_end, before, PR.end_points(val_runs, specs[m])[1])
    ideal = MT.validate(true_end, before, PR.end_points(val_runs, truth)[1])
    return DoubleSquareResult(out, ideal, specs, n_calibration, n_trials)
