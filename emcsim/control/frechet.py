"""Exact discrete Frechet distance (Eiter & Mannila, 1994).

The coupling distance of two polygonal curves given by their vertices: the
minimum, over monotone couplings of the vertex sequences, of the largest
distance between coupled vertices. The dynamic program is

    ca[i, j] = max(d(P_i, Q_j), min(ca[i-1, j], ca[i-1, j-1], ca[i, j-1]))

computed here on *squared* distances (``max``/``min`` commute with the
monotone ``sqrt``), with one rolling row, and a square root at the end. For the
default horizon (a reference segment of 10 points) :func:`frechet_sq_m10` keeps the row
in registers (the same operations in the same order).

shapely 2.2's ``frechet_distance`` is not used: it returns values that are
too large on some inputs. The tests validate this kernel against an
independent recursive implementation and a brute force over couplings.
"""

from __future__ import annotations

import numpy as np

from emcsim._jit import nb

__all__ = ["LANES", "LANES_OUT", "LANE_POINTS", "frechet_distance", "frechet_sq",
           "frechet_sq_lanes", "frechet_sq_m10", "frechet_sq_of", "lanes_buffer"]

#: Curves per call of :func:`frechet_sq_lanes` (a compile-time constant: the loops over the
#: lanes are the innermost, so LLVM turns them into vector instructions).
LANES = 32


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


@nb.njit(cache=True, inline="always")
def frechet_sq_of(p: np.ndarray, q: np.ndarray, row: np.ndarray | None) -> float:
    """:func:`frechet_sq_m10` for ``q`` of 10 points, else :func:`frechet_sq` (the same
    value).

    ``row`` is None in a scratch of H = 10 (:func:`emcsim.control.mpc.make_scratch`), where
    every segment has 10 points: numba then prunes the general program from the kernel
    by the argument's type (``row is None``), so a kernel of the default horizon neither
    types nor compiles it (a cold cache's first episode compiles less).
    """
    if row is None:
        return frechet_sq_m10(p, q, row)
    if q.shape[0] == 10:
        return frechet_sq_m10(p, q, row)
    return frechet_sq(p, q, row)


@nb.njit(cache=True)
def frechet_sq_m10(p: np.ndarray, q: np.ndarray, row: np.ndarray) -> float:
    """:func:`frechet_sq` for ``q`` of exactly 10 points (H = 10, the default horizon),
    with the rolling row in registers: the same operations in the same order, so the
    same value bit for bit, without a load and a store per cell of the program (15 % of
    an evaluation, ``emcsim bench``).

    Parameters
    ----------
    p : ndarray, shape (n, >=2)
    q : ndarray, shape (10, >=2)
    row : ndarray or None
        Unused (the signature of :func:`frechet_sq`, so that a kernel can take either).
    """
    n = p.shape[0]
    q0x = q[0, 0]
    q0y = q[0, 1]
    q1x = q[1, 0]
    q1y = q[1, 1]
    q2x = q[2, 0]
    q2y = q[2, 1]
    q3x = q[3, 0]
    q3y = q[3, 1]
    q4x = q[4, 0]
    q4y = q[4, 1]
    q5x = q[5, 0]
    q5y = q[5, 1]
    q6x = q[6, 0]
    q6y = q[6, 1]
    q7x = q[7, 0]
    q7y = q[7, 1]
    q8x = q[8, 0]
    q8y = q[8, 1]
    q9x = q[9, 0]
    q9y = q[9, 1]
    px = p[0, 0]
    py = p[0, 1]
    dx = px - q0x
    dy = py - q0y
    r0 = max(0.0, dx * dx + dy * dy)
    dx = px - q1x
    dy = py - q1y
    r1 = max(r0, dx * dx + dy * dy)
    dx = px - q2x
    dy = py - q2y
    r2 = max(r1, dx * dx + dy * dy)
    dx = px - q3x
    dy = py - q3y
    r3 = max(r2, dx * dx + dy * dy)
    dx = px - q4x
    dy = py - q4y
    r4 = max(r3, dx * dx + dy * dy)
    dx = px - q5x
    dy = py - q5y
    r5 = max(r4, dx * dx + dy * dy)
    dx = px - q6x
    dy = py - q6y
    r6 = max(r5, dx * dx + dy * dy)
    dx = px - q7x
    dy = py - q7y
    r7 = max(r6, dx * dx + dy * dy)
    dx = px - q8x
    dy = py - q8y
    r8 = max(r7, dx * dx + dy * dy)
    dx = px - q9x
    dy = py - q9y
    r9 = max(r8, dx * dx + dy * dy)
    for i in range(1, n):
        px = p[i, 0]
        py = p[i, 1]
        dx = px - q0x
        dy = py - q0y
        diag = r0
        r0 = max(r0, dx * dx + dy * dy)
        dx = px - q1x
        dy = py - q1y
        up = r1
        r1 = max(min(min(up, diag), r0), dx * dx + dy * dy)
        diag = up
        dx = px - q2x
        dy = py - q2y
        up = r2
        r2 = max(min(min(up, diag), r1), dx * dx + dy * dy)
        diag = up
        dx = px - q3x
        dy = py - q3y
        up = r3
        r3 = max(min(min(up, diag), r2), dx * dx + dy * dy)
        diag = up
        dx = px - q4x
        dy = py - q4y
        up = r4
        r4 = max(min(min(up, diag), r3), dx * dx + dy * dy)
        diag = up
        dx = px - q5x
        dy = py - q5y
        up = r5
        r5 = max(min(min(up, diag), r4), dx * dx + dy * dy)
        diag = up
        dx = px - q6x
        dy = py - q6y
        up = r6
        r6 = max(min(min(up, diag), r5), dx * dx + dy * dy)
        diag = up
        dx = px - q7x
        dy = py - q7y
        up = r7
        r7 = max(min(min(up, diag), r6), dx * dx + dy * dy)
        diag = up
        dx = px - q8x
        dy = py - q8y
        up = r8
        r8 = max(min(min(up, diag), r7), dx * dx + dy * dy)
        diag = up
        dx = px - q9x
        dy = py - q9y
        up = r9
        r9 = max(min(min(up, diag), r8), dx * dx + dy * dy)
        diag = up
    return r9


#: Points of both curves in :func:`frechet_sq_lanes` (the default horizon H = 10): with
#: every offset a constant the compiler can prove the lanes' loads and stores apart.
LANE_POINTS = 10
_TY = LANE_POINTS * LANES
_R = 2 * LANE_POINTS * LANES
_DG = _R + LANE_POINTS * LANES
#: The offset of the results in the buffer of :func:`frechet_sq_lanes`.
LANES_OUT = _R + (LANE_POINTS - 1) * LANES


def lanes_buffer() -> np.ndarray:
    """A work buffer for :func:`frechet_sq_lanes`."""
    return np.empty(_DG + LANES)


@nb.njit(cache=True)
def frechet_sq_lanes(buf: np.ndarray, q: np.ndarray) -> None:
    """:func:`frechet_sq` of :data:`LANES` curves ``P_l`` against one ``q``, each of
    :data:`LANE_POINTS` points.

    The same operations in the same order for each curve as :func:`frechet_sq`, so the same
    value bit for bit; the curves are the innermost loop, which the compiler turns into
    vector instructions (about 40 % of the time of :data:`LANES` calls of
    :func:`frechet_sq_m10`, ``emcsim bench``). One flat buffer holds everything at
    constant offsets: the compiler can then tell the loads and stores apart, which
    vectorization needs (with the sizes as arguments it cannot, and does not).

    Parameters
    ----------
    buf : ndarray (:func:`lanes_buffer`)
        In: ``P_l``'s x of point ``i`` at ``buf[i * LANES + l]``, its y at
        ``buf[(LANE_POINTS + i) * LANES + l]``. Out: the squared distance of ``P_l`` at
        ``buf[LANES_OUT + l]``. The rest is scratch.
    q : ndarray, shape (LANE_POINTS, >=2)
        The common curve.
    """
    qx = q[0, 0]
    qy = q[0, 1]
    for lane in range(LANES):
        dx = buf[lane] - qx
        dy = buf[_TY + lane] - qy
        buf[_R + lane] = max(0.0, dx * dx + dy * dy)
    for j in range(1, LANE_POINTS):
        qx = q[j, 0]
        qy = q[j, 1]
        for lane in range(LANES):
            dx = buf[lane] - qx
            dy = buf[_TY + lane] - qy
            buf[_R + j * LANES + lane] = max(buf[_R + (j - 1) * LANES + lane],
                                             dx * dx + dy * dy)
    for i in range(1, LANE_POINTS):
        qx = q[0, 0]
        qy = q[0, 1]
        for lane in range(LANES):
            dx = buf[i * LANES + lane] - qx
            dy = buf[_TY + i * LANES + lane] - qy
            buf[_DG + lane] = buf[_R + lane]
            buf[_R + lane] = max(buf[_R + lane], dx * dx + dy * dy)
        for j in range(1, LANE_POINTS):
            qx = q[j, 0]
            qy = q[j, 1]
            for lane in range(LANES):
                dx = buf[i * LANES + lane] - qx
                dy = buf[_TY + i * LANES + lane] - qy
                up = buf[_R + j * LANES + lane]
                buf[_R + j * LANES + lane] = max(min(min(up, buf[_DG + lane]),
                                                     buf[_R + (j - 1) * LANES + lane]),
                                                 dx * dx + dy * dy)
                buf[_DG + lane] = up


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

    Raises
    ------
    TypeError
        ``P`` or ``Q`` is not an array of numbers.
    ValueError
        A shape other than (n, 2), n >= 1, or a coordinate that is not finite.

    Examples
    --------
    >>> import numpy as np
    >>> frechet_distance(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 1.0], [1.0, 1.0]]))
    1.0
    """
    arrays = []
    for name, a in (("P", P), ("Q", Q)):
        try:
            arr = np.ascontiguousarray(a, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{name}: {type(a).__name__} is not an array of numbers "
                            f"({exc}); allowed: an array of shape (n, 2)") from None
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
            raise ValueError(f"{name}: shape {arr.shape} is not allowed; allowed: (n, 2), "
                             "n >= 1")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name}: has a NaN or infinite coordinate; allowed: finite "
                             "numbers")
        arrays.append(arr)
    return float(_frechet(*arrays))
