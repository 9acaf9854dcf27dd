"""Experiments: statistics, sweeps, stores and the SLA planner."""
