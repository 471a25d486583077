"""Fleets: what the units of one robot model share becomes the prior of the next unit.

* :mod:`manipcal.fleet.prior`: the population of K calibrations by empirical Bayes (the fleet
  mean, the unit-to-unit covariance shrunk where K is small, the share each parameter holds),
  ``fleet_prior.json``, and where a unit lies in its fleet;
* :mod:`manipcal.fleet.calibrate`: ``calibrate --prior``: the diagnosis under the fleet's prior;
* :mod:`manipcal.fleet.batch`: ``fleet calibrate DIR --jobs N``, every unit in a process pool,
  and the fleet report;
* :mod:`manipcal.fleet.cli`: the ``fleet`` command.
"""
from .prior import FleetPrior, estimate_fleet, load_fleet_prior, unit_posterior

__all__ = ["FleetPrior", "estimate_fleet", "load_fleet_prior", "unit_posterior"]
