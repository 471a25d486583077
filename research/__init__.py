"""Study code beside the library (research/README.md): run each from the checkout root as
``python -m research.NAME``. Nothing in ``manipcal`` imports from here; the wheel does not ship it."""
