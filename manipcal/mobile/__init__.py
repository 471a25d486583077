"""Wheeled bases: session reader, base model and odometry, trace calibration, diagnosis.

Public API (re-exported here): :func:`read_session`, :class:`Session`, :class:`Run`.
The heavier modules (``base``, ``trace``, ``diagnose``) are imported explicitly.
"""
from ..io.optiodom import Run, Session, read_run, read_session, ticks_per_rad

__all__ = ["Run", "Session", "read_run", "read_session", "ticks_per_rad"]
