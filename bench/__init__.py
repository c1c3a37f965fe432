"""Benchmarks: each module measures one part of doorqual against a plain peer in the same run.

Run one from the repository root as `.venv/bin/python -m bench.NAME` (`make bench` runs them
all); `bench._common` holds what they share.
"""
