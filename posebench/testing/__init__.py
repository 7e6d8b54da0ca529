"""Helpers for testing and benchmarking posebench (not used by the library itself).

:mod:`posebench.testing.workloads` holds the seeded synthetic workloads that the tests check and
the benchmarks time, defined once.
"""
