"""manipcal.pipeline.run."""
