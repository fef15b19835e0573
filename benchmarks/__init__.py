"""Benchmarks: ``python -m benchmarks.NAME`` from the repository root (see ``results/README.md``)."""
