"""Benchmarks of vicdmp against its peer libraries and the physics limit (run: python benchmarks/run.py)."""
