"""Metrics studies, benchmarks and reports over the library."""
