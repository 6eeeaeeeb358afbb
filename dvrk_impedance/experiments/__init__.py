"""Experiments: scenarios and their checks, run metrics and plots, the runner (dvrk-run)."""
