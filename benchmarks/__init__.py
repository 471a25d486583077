"""manipcal's benchmarks: run each from the checkout root as ``python -m benchmarks.NAME``
(benchmarks/README.md lists them and their figures). Nothing here is imported by the library."""
