"""manipcal.mobile.papers."""
