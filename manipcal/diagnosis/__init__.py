"""manipcal.diagnosis."""
