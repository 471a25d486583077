"""manipcal.cli.common."""
