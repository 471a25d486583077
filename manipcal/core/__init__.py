"""manipcal.core."""
