"""Benchmark and check scripts; the ones that need test fixtures run as ``python -m scripts.NAME``."""
