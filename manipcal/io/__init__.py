"""manipcal.io.files."""
