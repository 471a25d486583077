"""The measurement problem's arm part as observed points: what the report's plots draw.

The error and evidence plots of a tracker run (:mod:`manipcal.report.markdown`,
:mod:`manipcal.report.evidence`) draw, per pose, a measured point against the arm's predicted one.
Every kind of the measurement layer has such a point, in its model's frame (each pose's tracker
frame for markers and points, the robot base frame for contacts), with what is measured of it:

* ``point``: the tool point and the measured point (all three axes);
* ``markers``: the centroid of the markers seen in the pose, ``p + R o_bar`` (``o_bar`` the mean
  fitted offset of those markers; its Jacobian as a marker's, ``Jp - R [o_bar]x Jr``), and the
  centroid of the measured ones: a point measurement of that centroid (all three axes);
* ``plane``: the tip, and its plane at the fitted pose; only the normal n is measured, so both are
  taken along it, ``n n^T p`` and ``n d`` (the Jacobian ``n n^T Jp``);
* ``socket``: the tip and the socket's fitted position (all three axes).

Projecting a plane contact on its normal makes the evidence plots' least squares the honest one:
the point of a joint effect, ``d . e / |d|^2`` with ``d`` and ``e`` projected, is
``(n . e) / (n . d)``, what the one measured distance says of the joint's change, and its noise
per metre ``1 / |n . d|``; nothing the contact does not see enters a point.

:class:`ObservedArm` offers what :mod:`manipcal.report.evidence` uses of an arm model
(``effects``, ``effect_slices``, ``evaluate``, ``with_effects``) on these points;
:func:`observation_residuals` gives each observation's signed error (measured - model) as a
3-vector, its norm the kind's own error (a marker's distance, a contact's distance to its plane
or socket: :meth:`Problem.errors`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..arm.model import skew
from ..effects.effect import PoseSet
from .problem import Problem


@dataclass(frozen=True)
class _Segment:
    """The poses ``start:stop`` of one model: its frame, and for markers the offsets' centroid,
    for planes the projector on the normal."""

    start: int
    stop: int
    frame: str
    shift: np.ndarray | None = None   # (n, 3) [m], tip frame: the seen markers' mean offset
    proj: np.ndarray | None = None    # (n, 3, 3): n n^T of each contact's plane


class ObservedArm:
    """The arm of a measurement problem, evaluated at each pose's observed point (module docstring).

    Parameters
    ----------
    prob : Problem
        The problem on the poses to draw (its models anchored), carrying the effects.
    z : ndarray, shape (len z,)
        A fit of it: the nuisance parameters (marker offsets, planes, sockets) are read here and
        held; the arm's parameters are ``z[:P]`` and are the ``x`` :meth:`evaluate` takes.

    Attributes
    ----------
    measured : ndarray, shape (N, 3) [m]
        What was measured of each pose's point (see the module docstring).
    """

    def __init__(self, prob: Problem, z: np.ndarray, _segments=None, _measured=None):
        self.arm, self.robot = prob.arm, prob.arm.robot
        self._prob = prob
        if _segments is None:
            _segments, _measured = _observed(prob, np.asarray(z, dtype=float))
        self._segments, self.measured = _segments, _measured

    @property
    def effects(self):
        return self.arm.effects

    def effect_slices(self) -> list[slice]:
        return self.arm.effect_slices()

    def space(self):
        return self.arm.space()

    def with_effects(self, effects) -> "ObservedArm":
        """The same observed points under an arm with other effects (appended to the same head)."""
        return ObservedArm(self._prob.with_arm(self.arm.with_effects(effects)), None, self._segments, self.measured)

    def evaluate(self, x: np.ndarray, poses: PoseSet, jacobian: bool = True):
        """Each pose's observed point (N, 3) [m] and its Jacobian d p / d x (N, 3, P) (None without
        ``jacobian``), as :meth:`manipcal.arm.model.ArmModel.evaluate`.

        ``poses`` are the problem's poses in :meth:`Problem.poses` order (their drivers may differ:
        the evidence of thermal growth evaluates at another temperature)."""
        P = len(self.arm.space())
        p = np.zeros((poses.n, 3))
        J = np.zeros((poses.n, 3, P)) if jacobian else None
        for s in self._segments:
            sub = poses.subset(np.arange(s.start, s.stop))
            if s.shift is not None:   # markers: the centroid of those seen, on the probe's frame
                pp, R, JJ = self.arm.evaluate_frames(x, sub)
                pp = pp + np.einsum("nij,nj->ni", R, s.shift)
                JJ = JJ[:, :3] - (R @ skew(s.shift)) @ JJ[:, 3:] if jacobian else None
            else:
                pp, JJ = self.arm.evaluate(x, sub, jacobian=jacobian, frame=s.frame)
            if s.proj is not None:    # a plane contact: along its normal only
                pp = np.einsum("nij,nj->ni", s.proj, pp)
                JJ = s.proj @ JJ if jacobian else None
            p[s.start:s.stop] = pp
            if jacobian:
                J[s.start:s.stop] = JJ
        return p, J


def _observed(prob: Problem, z: np.ndarray):
    """The segments of :class:`ObservedArm` and the measured points (N, 3) [m]."""
    segments, measured, start = [], [], 0
    for m, sl in zip(prob.measurements, prob.slices()):
        th, n = z[sl], m.poses.n
        seg = dict(start=start, stop=start + n, frame=m.frame)
        if m.kind == "markers":
            o = th.reshape(-1, 3)
            seen = m.seen.astype(float)
            count = seen.sum(axis=1, keepdims=True)
            seg["shift"] = seen @ o / count
            measured.append(np.nansum(np.where(m.seen[:, :, None], m.p_meas, 0.0), axis=1) / count)
        elif m.kind == "plane":
            normals, d = m.normals(th)
            nk = normals[m.plane]
            seg["proj"] = np.einsum("ni,nj->nij", nk, nk)
            measured.append(nk * d[m.plane][:, None])
        elif m.kind == "socket":
            measured.append(th.reshape(-1, 3)[m.socket])
        else:
            measured.append(np.asarray(m.p_meas, dtype=float))
        segments.append(_Segment(**seg))
        start += n
    return tuple(segments), np.vstack(measured)


def observation_residuals(prob: Problem, z: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per model, each observation's pose (M,) int (into the model's poses) and its signed error
    (M, 3) [m], measured - model, in the model's frame, observations in :meth:`Problem.errors`
    order: a point's or a seen marker's difference, a plane contact's ``-s n`` (``s`` the tip's
    signed distance to its plane), a socket contact's socket minus tip. Its norm is the error
    :meth:`Problem.errors` gives."""
    x = z[: len(prob.arm.space())]
    out = []
    for m, sl in zip(prob.measurements, prob.slices()):
        o, th = prob.arm_output(m, x, False), z[sl]
        if m.kind == "markers":
            n_idx, k_idx = np.nonzero(m.seen)
            out.append((n_idx, m.p_meas[n_idx, k_idx] - m.predict(o, th)[n_idx, k_idx]))
        elif m.kind == "plane":
            normals, _ = m.normals(th)
            out.append((np.arange(m.poses.n), -m.signed_distance(o, th)[:, None] * normals[m.plane]))
        elif m.kind == "socket":
            out.append((np.arange(m.poses.n), th.reshape(-1, 3)[m.socket] - o.p))
        else:
            out.append((np.arange(m.poses.n), m.p_meas - o.p))
    return out
