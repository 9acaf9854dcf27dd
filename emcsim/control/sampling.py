"""Samplers: map uniforms to primitive indices (paper II-B1, IV-A, IV-D).

Every sampler consumes uniforms ``u`` in ``[0, 1)`` drawn from a named stream
and returns primitive indices. Drawing uniforms first and mapping them second
keeps common random numbers across samplers: the uniform sampler maps
``u -> floor(u K)``, the multinomial M(n, 1/K, ..., 1/K) of the paper, and a
prior sampler (issue 4) maps the same ``u`` through its own inverse CDF.
"""

from __future__ import annotations

import numpy as np

from emcsim._jit import nb

__all__ = ["uniform_index", "uniform_indices", "uniform_into"]


def uniform_indices(u: np.ndarray, K: int) -> np.ndarray:  # noqa: N803 - the paper's symbol
    """Uniform sampling with replacement: ``floor(u K)``, clipped to ``K - 1``.

    Parameters
    ----------
    u : ndarray
        Uniforms in ``[0, 1)``, any shape.
    K : int
        Library size.

    Returns
    -------
    ndarray of int64, the shape of ``u``.
    """
    return np.minimum((np.asarray(u) * K).astype(np.int64), K - 1)


@nb.njit(cache=True, inline="always")
def uniform_index(u: float, K: int) -> int:  # noqa: N803
    """:func:`uniform_indices` of one uniform (for kernels)."""
    return min(int(u * K), K - 1)


@nb.njit(cache=True)
def uniform_into(u: np.ndarray, K: int, out: np.ndarray) -> None:  # noqa: N803
    """:func:`uniform_indices` written into ``out`` (one call, for the hot path)."""
    for k in range(u.shape[0]):
        out[k] = uniform_index(u[k], K)
