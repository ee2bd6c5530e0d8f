"""Benchmarks (DESIGN.md §6): speed as ratios between back ends, measured in one run.

Never run as tests.  :mod:`dodge.bench.kernels` times the region-engine
kernels (the CLI wires it as ``dodge bench kernels``);
:mod:`dodge.bench.build_distance` the graph's frame distance matrix.
"""
