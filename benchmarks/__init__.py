"""Speed and parity measurements; each runs as `python benchmarks/<name>.py`."""
