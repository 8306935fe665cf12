"""Benchmarks of the pure core against peer libraries (``radar-repr bench ...``)."""
