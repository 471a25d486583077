"""manipcal.report.markdown."""
