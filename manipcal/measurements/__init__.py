"""Measurement models: what one pose measures, beyond one tracker point.

One small module per model, all under one protocol (:mod:`manipcal.measurements.model`): a model's
residual and its Jacobian with respect to the tool point(s) (and the probe orientation) and to
its own nuisance parameters, composed with the arm's Jacobian by
:class:`~manipcal.measurements.problem.Problem`.

* :class:`PointModel` (``point``): one tracker point, the arm's tool point;
* :class:`MarkerModel` (``markers``): K markers of a rigid body in the tip frame, some hidden;
* :class:`PlaneModel` (``plane``): tip contacts with unknown planes;
* :class:`SocketModel` (``socket``): tip contacts with unknown fixed points, optionally with
  known distances between them.
"""
from .model import ArmOutput, Measurement
from .markers import MarkerModel
from .plane import PlaneModel
from .point import PointModel
from .problem import Problem
from .socket import SocketModel, parse_socket_distance

__all__ = ["ArmOutput", "Measurement", "MarkerModel", "PlaneModel", "PointModel", "Problem", "SocketModel",
           "parse_socket_distance"]
