"""manipcal.arm.model."""
