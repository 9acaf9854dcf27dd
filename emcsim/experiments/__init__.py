"""Experiments: sweeps, executors, result stores and tables, statistics (the capacity
planner is :mod:`emcsim.planning`)."""
