"""manipcal.viz.arm."""
