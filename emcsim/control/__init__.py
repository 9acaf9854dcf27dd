"""The numba MPC engine: vehicle model, primitive library, cost, sampling."""
