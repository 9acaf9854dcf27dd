"""Analysis scripts (run as ``python -m analysis.<name>``)."""
