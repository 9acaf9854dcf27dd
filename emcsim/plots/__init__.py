"""Figures from records; imported by nothing above it."""
