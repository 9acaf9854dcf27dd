"""Exact discrete Frechet distance (Eiter & Mannila, 1994).

The coupling distance of two polygonal curves given by their vertices: the
minimum, over monotone couplings of the vertex sequences, of the largest
distance between coupled vertices. The dynamic program is

    ca[i, j] = max(d(P_i, Q_j), min(ca[i-1, j], ca[i-1, j-1], ca[i, j-1]))

computed here on *squared* distances (``max``/``min`` commute with the
monotone ``sqrt``), with one rolling row, and a square root at the end.

shapely 2.2's ``frechet_distance`` is not used: it returns values that are
too large on some inputs. The tests validate this kernel against an
independent recursive implementation and a brute force over couplings.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["frechet_distance", "frechet_sq"]


@nb.njit(cache=True)
def frechet_sq(p: np.ndarray, q: np.ndarray, row: np.ndarray) -> float:
    """Squared discrete Frechet distance with a caller-provided work row.

    Parameters
    ----------
    p : ndarray, shape (n, >=2)
    q : ndarray, shape (m, >=2)
        Only the first two columns (x, y) are used.
    row : ndarray, shape (>= m,)
        Scratch space.

    Returns
    -------
    float
        The squared distance.
    """
    n = p.shape[0]
    m = q.shape[0]
    px = p[0, 0]
    py = p[0, 1]
    acc = 0.0
    for j in range(m):
        dx = px - q[j, 0]
        dy = py - q[j, 1]
        acc = max(acc, dx * dx + dy * dy)
        row[j] = acc
    for i in range(1, n):
        px = p[i, 0]
        py = p[i, 1]
        dx = px - q[0, 0]
        dy = py - q[0, 1]
        diag = row[0]
        left = max(row[0], dx * dx + dy * dy)
        row[0] = left
        for j in range(1, m):
            dx = px - q[j, 0]
            dy = py - q[j, 1]
            d = dx * dx + dy * dy
            up = row[j]
            best = min(min(up, diag), left)
            left = max(best, d)
            diag = up
            row[j] = left
    return row[m - 1]


@nb.njit(cache=True)
def _frechet(p: np.ndarray, q: np.ndarray) -> float:
    row = np.empty(q.shape[0])
    return np.sqrt(frechet_sq(p, q, row))


def frechet_distance(P: np.ndarray, Q: np.ndarray) -> float:  # noqa: N803 - curve names
    """Exact discrete Frechet distance of two planar curves.

    Parameters
    ----------
    P : array_like, shape (n, 2)
    Q : array_like, shape (m, 2)

    Returns
    -------
    float

    Examples
    --------
    >>> import numpy as np
    >>> frechet_distance(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 1.0], [1.0, 1.0]]))
    1.0
    """
    p = np.ascontiguousarray(P, dtype=np.float64)
    q = np.ascontiguousarray(Q, dtype=np.float64)
    for name, a in (("P", p), ("Q", q)):
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1:
            raise ValueError(f"{name}: shape {a.shape} is not allowed; allowed: (n, 2), n >= 1")
    return float(_frechet(p, q))
