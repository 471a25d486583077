"""The figure of docs/mobile_manipulator.md: a simulated TIAGo session as a user records it.

    PYTHONPATH=$PWD python scripts/mobile_manipulator_figure.py [--out docs/mobile_manipulator.png]

Left: the room from above, the tracker's frame: the base's path (its odometry frame mapped by
the session's registration), the stations where it stood (numbered in driving order) and the
measured tool points. Right: the first two stations of the log against time: the base's speed
from the wheels, one arm joint, and the rows that hold a measurement (the base at rest, the arm
holding a pose).
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pinocchio as pin

from manipcal.io.files import save_png
from manipcal.mobile import model as B
from manipcal.mobile_arm.model import load_mobile
from manipcal.mobile_arm.simulate import MobileTruth, simulate_session
from manipcal.report.figlayout import EDGE, Margins, grid, set_title, top_margin
from manipcal.viz.scene import import_pyplot

log = logging.getLogger("mobile_manipulator_figure")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "mobile_manipulator.png")
    args = ap.parse_args()
    mm = load_mobile("tiago")
    sim = simulate_session(mm, MobileTruth(wheel_diameter={1: 0.005 * mm.spec.diameters[0]}, base_tilt=(1e-4, 1e-4)),
                           stations=6, poses_per_station=12, seed=4, hold_s=1.0, move_s=1.5)
    R, t = pin.exp3(sim.x[3:6]), sim.x[:3]
    path = np.column_stack([sim.pose[:, :2], np.zeros(len(sim.pose))]) @ R.T + t
    meas = np.isfinite(sim.p_meas[:, 0])
    plt = import_pyplot()
    fig, axes, layout = grid(plt, 1, 2, 3.6, 3.6, Margins(right=0.3, bottom=0.6, wspace=1.0))
    ax = axes[0, 0]
    ax.plot(path[:, 0], path[:, 1], "-", color="0.6", lw=1, label="base path")
    for s in range(int(sim.station.max()) + 1):
        k = np.flatnonzero(sim.station == s)[0]
        ax.plot(*path[k, :2], "s", color="tab:blue", ms=6, label="station" if s == 0 else None)
        ax.annotate(str(s + 1), path[k, :2], textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.plot(sim.p_meas[meas, 0], sim.p_meas[meas, 1], ".", color="tab:orange", ms=3, label="measured tool points")
    ax.plot(0, 0, "k^", ms=7, label="tracker")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x, tracker frame [m]")
    ax.set_ylabel("y, tracker frame [m]")
    ax.legend(fontsize=7, loc="best")
    raised = set_title(ax, "the room from above", 9, layout.axes_h)
    ax = axes[0, 1]
    end = np.flatnonzero(sim.station == 2)[0]
    tt = sim.t[:end]
    d = np.diff(sim.w[:end], axis=0, prepend=sim.w[:1]) @ B.odometry_matrix(mm.spec, np.zeros(len(B.param_space(mm.spec)))).T
    speed = np.hypot(d[:, 0], d[:, 1]) / (sim.t[1] - sim.t[0])
    ax.plot(tt, speed, "-", color="0.4", lw=1, label="base speed [m/s]")
    ax.plot(tt, sim.q[:end, 2], "-", color="tab:green", lw=1, label="arm 2 joint, q3 [rad]")
    m = meas[:end]
    ax.plot(tt[m], sim.q[:end][m, 2], "o", color="tab:orange", ms=3, label="tracker measures")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("logged value")
    ax.legend(fontsize=7, loc="upper right")
    set_title(ax, "the log: drive, then poses at rest", 9, layout.axes_h)
    bottom, left = layout.place_labels(axes)
    layout.set_margins(left=left[0, 0] + EDGE, bottom=bottom.max() + EDGE, wspace=left[0, 1] + 0.3,
                       top=top_margin(axes[0, 0], 9, raised=raised))
    save_png(fig, args.out)
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
