"""Simulated fleets: units of one robot model that share a systematic deviation.

Each unit is a :class:`manipcal.arm.simulate.SimSpec` of its own seed (its own random geometry,
masses, tool, tracker place and noise), on top of what the fleet shares: joint offsets at joints
2 and 4 and the compliance of joints 2 and 4 (:func:`manipcal.arm.simulate.compliant_scenario`:
each sag moves the reflector by about 0.3 mm). The unit-to-unit spread is a fraction
``spread`` of the shared part: the offsets and compliances scatter by that share of their
shared value, the random geometry of every placement by a standard deviation sized on the shared
part (per component, so that the geometry moves the reflector by ``spread`` times what the shared
part does), the link masses by 5 %.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..arm.simulate import SimSpec, compliant_scenario, lever_and_torque
from ..effects import Transmission

#: The fleet's shared joint offsets [rad] (what the casting and the mastering fixture share).
SHARED_OFFSETS = {2: 1.0e-3, 4: -1.3e-3}
#: Joints whose compliance the fleet shares (same gearbox type).
SHARED_COMPLIANT = (2, 4)
#: The unit-to-unit spread over the shared part (the issue's 3-5x smaller: 1/4).
SPREAD = 0.25
#: RMS displacement of the reflector by the shared part [m] (module docstring).
SHARED_DISPLACEMENT_M = 8e-4
#: Relative scatter of a unit's link masses (one casting: less than the 15 % of an unknown robot).
MASS_SCATTER = 0.05


def unit_spec(robot, unit: int, n_poses: int, *, fleet_seed: int = 0, spread: float = SPREAD,
              fault: dict | None = None, q_fixed: dict | None = None) -> SimSpec:
    """The :class:`SimSpec` of unit ``unit`` of a simulated fleet.

    Parameters
    ----------
    robot : Robot
    unit : int
        The unit's index; its seed is ``1000 * fleet_seed + unit``.
    n_poses : int
    fleet_seed : int
        Seeds the fleet (its shared compliances are sized on it).
    spread : float
        Unit-to-unit spread as a share of the shared part.
    fault : dict, optional
        SimSpec fields of a fault the fleet lacks, e.g. :func:`transmission_fault`'s, or
        ``compliance_factor`` ``{2: 2.0}`` (a joint twice as compliant: half the stiffness).
    q_fixed : dict, optional
        Joints held (SimSpec.q_fixed).

    Returns
    -------
    SimSpec
    """
    seed = 1000 * fleet_seed + unit
    rng = np.random.default_rng([fleet_seed, unit, 7])
    shared = compliant_scenario(robot, n_poses, fleet_seed, joints=SHARED_COMPLIANT)
    comp = {j: c * (1.0 + spread * rng.normal()) for j, c in shared.compliance.items()}
    offs = {j: v + spread * abs(v) * rng.normal() for j, v in SHARED_OFFSETS.items()}
    # the random geometry's displacement is ~5 sd (21 translations, 21 rotations at ~0.5 m), the
    # shared part's ~0.8 mm (two ~1.2 mrad offsets at ~0.5 m, two 0.3 mm sags): sd = spread x 0.16 mm
    geo = spread * SHARED_DISPLACEMENT_M / 5.0
    kw = dict(fault or {})
    factor = kw.pop("compliance_factor", {})
    for j, f in factor.items():
        comp[j] = comp.get(j, 0.0) * f
    spec = SimSpec(n_poses=n_poses, seed=seed, compliance=comp, joint_offset=offs, geometry_m=geo,
                   geometry_rad=geo, mass_scatter=MASS_SCATTER, q_fixed=dict(q_fixed or {}))
    return dataclasses.replace(spec, **kw)


def transmission_fault(robot, joint: int = 6, displacement: float = 3e-4, seed: int = 0) -> dict:
    """A transmission error at ``joint`` sized to move the reflector by ``displacement`` [m]
    (as :func:`manipcal.arm.simulate.hidden_effect_scenario` sizes it), as a ``fault``."""
    lever, _ = lever_and_torque(robot, joint, np.random.default_rng(1000 + seed))
    how = Transmission.hidden(displacement, lever, 0.0, 0.0)   # the effect says which SimSpec field hides it
    return {how["field"]: {joint: how["size"]}}


def write_fleet(robot, folder, n_units: int, n_poses: int, *, fleet_seed: int = 0, faults: dict | None = None,
                spread: float = SPREAD) -> list:
    """Tracker CSVs of a simulated fleet, ``folder/unitNN.csv`` (noise-free points in ``x_true``...).

    Parameters
    ----------
    faults : dict, optional
        ``{unit: fault}`` (:func:`unit_spec`'s ``fault``).

    Returns
    -------
    list of (Path, SimSpec)
    """
    from pathlib import Path

    from ..arm.simulate import simulate
    from ..io.tracker import TrackerData, write_tracker_csv

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(n_units):
        spec = unit_spec(robot, k, n_poses, fleet_seed=fleet_seed, spread=spread, fault=(faults or {}).get(k))
        cols, truth = simulate(robot, spec)
        data = TrackerData(q=cols["q"], p=cols["p"], station=cols["station"], temp_c=None, rot=None,
                           direction=cols["direction"], source="", rows=np.arange(1, n_poses + 1))
        path = folder / f"unit{k:02d}.csv"
        write_tracker_csv(path, data, extra={f"{c}_true": truth.p_true[:, i] * 1e3 for i, c in enumerate("xyz")})
        out.append((path, spec))
    return out
