"""baselines: see README.md."""
