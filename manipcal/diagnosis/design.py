"""Joints the poses do not move: what a calibration that goes ahead cannot identify because of them.

A design with too few distinct poses is refused (:func:`manipcal.io.tracker.check_distinct_poses`).
One with enough poses in which some joint never moves, or moves a few degrees only, is fitted,
but part of the model is then not what its name says:

- the error frames on either side of a joint that never moves are one fixed frame: some of their
  components, and the joint's offset, cannot be told apart (the pivoted QR keeps some of them and
  their fitted values hold the sum, right at the one angle measured);
- the effects of the joint's motion (a cyclic transmission error, a ripple table, backlash) are
  not applicable;
- a prediction with the joint at another angle is not backed by the data.

:func:`still_joint_notes` finds such joints and says which parameters and effects they cost,
found on the data: the components the identifiability analysis keeps on a copy of the poses in
which that joint alone is spread over its range, but not on the poses as measured, and the
effects applicable on that copy but not on the measured poses (with the effects' own reasons).
The calibration reports them (``report.json``, ``identifiability.design_notes``; ``report.md``,
the identifiability section) and warns (:class:`~manipcal.errors.CalibrationWarning`).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from ..effects import ERROR_FRAME_COMPONENTS
from ..effects.effect import PoseSet, registered_effects   # the registry: filled by importing manipcal.effects

__all__ = ["MIN_SPAN_RAD", "NEVER_MOVES", "still_joint_notes", "design_note_warning"]

#: A revolute joint whose readings span no more than this [rad] (or a prismatic one [m]) never
#: moves: 1e-5 rad moves a point 1 m away by 10 um, a laser tracker's noise (the tolerance under
#: which two readings are one pose, :data:`manipcal.io.tracker.SAME_POSE`).
NEVER_MOVES = 1e-5

#: A revolute joint that moves over less than this [rad] moves too little to tell the error frame
#: after it from the one before: a 1 mm error of the far frame, rotated by the joint, changes the
#: point by span x 1 mm, 87 um over 5 deg, a few times a laser tracker's 10-30 um noise; below
#: it the two frames are told apart by little more than the noise.
MIN_SPAN_RAD = np.radians(5.0)

#: Poses the identifiability analysis of the notes runs on at most (evenly through the file, plus
#: each joint's extreme poses): the rank of some 60 columns is settled long before, and a file of
#: 200,000 poses would otherwise pay two Jacobians of it per still joint.
MAX_POSES = 2000

#: The spread given to a joint in the reference copy of the poses [rad]: its limits, or one turn
#: about its measured value for a continuous joint (limits beyond +-pi).
_TURN = np.pi


def _reference(robot, poses: PoseSet, j: int, seed: int = 0) -> PoseSet:
    """``poses`` with joint ``j`` (0-based) alone spread evenly over its range, in a seeded
    random order (uncorrelated with the others), approached from both sides."""
    q = poses.q.copy()
    mid = float(np.median(q[:, j]))
    lo, hi = float(robot.lower[j]), float(robot.upper[j])
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi - lo > 2 * _TURN:
        lo, hi = mid - _TURN, mid + _TURN
    q[:, j] = np.random.default_rng(seed).permutation(np.linspace(lo, hi, poses.n))
    direction = None
    if poses.direction is not None:
        direction = poses.direction.copy()
        direction[:, j] = np.where(np.arange(poses.n) % 2, 1, -1)
    return replace(poses, q=q, direction=direction)


def _sample(poses: PoseSet, rot=None):
    """At most :data:`MAX_POSES` poses (evenly, with each joint's extremes), and their rotations."""
    if poses.n <= MAX_POSES:
        return poses, rot
    q = poses.q
    idx = np.unique(np.concatenate([np.linspace(0, poses.n - 1, MAX_POSES).round().astype(int),
                                    q.argmin(axis=0), q.argmax(axis=0)]))
    return poses.subset(idx), None if rot is None else rot[idx]


def _unit(robot, j: int) -> tuple[bool, float]:
    prismatic = robot.joint_types()[j] == "prismatic"
    return prismatic, 1.0 if prismatic else np.degrees(1.0)


def still_joint_notes(robot, poses: PoseSet, geometry: Callable | None = None, rot=None) -> list[dict]:
    """The joints the poses do not move (or move over less than :data:`MIN_SPAN_RAD`), and what
    cannot be identified because of each.

    Parameters
    ----------
    robot : Robot
    poses : PoseSet
        Every pose of the calibration.
    geometry : callable, optional
        ``geometry(poses, rot) -> set of str``: the names of the geometric parameters (joint
        offsets and error-frame components) identifiable on ``poses`` (the diagnosis's own choice,
        :func:`manipcal.diagnosis.search.geometry_effects`). Without it no parameter is named.
    rot : ndarray, shape (N, 3, 3), optional
        Measured orientations, passed to ``geometry``.

    Returns
    -------
    list of dict
        One per such joint, in joint order: ``joint`` (1-based), ``moves`` (``"never"`` or
        ``"little"``), ``span`` and ``span_unit`` (``deg``, or ``m`` for a prismatic joint),
        ``value`` (the median reading, same unit), ``geometry_not_identifiable`` (parameter
        names; empty without ``geometry``), ``effects_not_identifiable`` (effect label -> the
        effect's reason) and ``text`` (the sentence the report and the warning print).
    """
    q = np.asarray(poses.q, dtype=float)
    if not len(q):
        return []
    span = np.ptp(q, axis=0)
    notes = []
    sample = None
    for j in range(q.shape[1]):
        prismatic, scale = _unit(robot, j)
        never = span[j] <= NEVER_MOVES
        if not (never or (not prismatic and span[j] < MIN_SPAN_RAD)):
            continue
        ref = _reference(robot, poses, j)
        effects = {}
        for cls in registered_effects("arm").values():
            if cls.kind != "joint":
                continue
            e = cls(j + 1)
            why = e.applicable(poses, robot)
            if why and not e.applicable(ref, robot):     # applicable were the joint to move
                effects[e.label] = why
        lost = []
        if geometry is not None:
            if sample is None:
                sample = _sample(poses, rot)
                kept = geometry(*sample)
            ref_s, rot_s = _sample(ref, rot)
            lost = sorted(geometry(ref_s, rot_s) - kept, key=_param_order)
        unit = "m" if prismatic else "deg"
        value = float(np.median(q[:, j])) * scale
        notes.append({"joint": j + 1, "moves": "never" if never else "little",
                      "span": float(span[j] * scale), "span_unit": unit, "value": value,
                      "geometry_not_identifiable": lost, "effects_not_identifiable": effects,
                      "text": _text(j + 1, never, float(span[j] * scale), value, unit, lost, effects, len(q))})
    return notes


def _param_order(name: str):
    """offset3 before e3_tx; error frames by joint, then component in their order."""
    if name.startswith("offset"):
        return (0, int(name[6:]), 0)
    j, _, c = name[1:].partition("_")
    return (1, int(j), ERROR_FRAME_COMPONENTS.index(c) if c in ERROR_FRAME_COMPONENTS else 99)


def _text(joint, never, span, value, unit, lost, effects, n) -> str:
    if never:
        head = f"joint {joint} never moves (at {value:.4g} {unit} in all {n} poses)"
        geo = ("the error frames on either side of it act as one fixed frame, so its offset is not told from them"
               + (f" and {', '.join(lost)}, identifiable were it to move, are not: the parameters kept hold their "
                  f"sum, right at {value:.4g} {unit} only" if lost else ""))
    else:
        head = f"joint {joint} moves over only {span:.3g} {unit} (less than {np.degrees(MIN_SPAN_RAD):.0f} deg)"
        geo = (f"the error frames on either side of it are told apart by that motion only (a 1 mm error of one "
               f"moves the point by {np.radians(span) * 1e3:.0f} um over it, about a tracker's noise)"
               + (f"; not identifiable: {', '.join(lost)}" if lost else ""))
    parts = [geo] + [f"{label} cannot be identified ({why})" for label, why in effects.items()]
    return (f"{head}: " + "; ".join(parts) + f". A prediction with joint {joint} elsewhere is not backed by "
            "these data: measure poses that move it over its range")


def design_note_warning(source, note: dict) -> str:
    """The :class:`~manipcal.errors.CalibrationWarning` text of a note: the file, then the note."""
    return f"{source}: {note['text']}"
