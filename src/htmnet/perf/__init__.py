"""Speed and memory measurements of a network (bench.py, scripts/bench_*.py)."""
