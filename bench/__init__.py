"""Benchmarks: ``python -m bench`` runs them all; ``python -m bench.bench_NAME`` runs one.

Each benchmark prints its measurements together with a baseline measured in the same run
and the ratio between the two, so that numbers stay comparable across machines.
"""
