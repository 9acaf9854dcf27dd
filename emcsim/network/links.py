"""Every server's link latencies as rows of one array, for kernels to draw from.

Server ``i``'s uplink (or downlink) latencies are the stream ``(name, i)`` of the episode
seed, drawn :data:`SIZE` at a time with the delay model's ``sample``: row ``i`` of
:attr:`LinkRows.buf` holds its next values ``buf[i, pos[i]:end[i]]``. A numba kernel reads
a value and advances ``pos[i]`` itself after :meth:`LinkRows.refill` made room (an empty
row is refilled, so the values are those of one ``sample`` call per block, in order). The
ideal channel (no model) gives zeros and draws nothing.

A model with distance bands (:class:`~emcsim.network.delays.BandedDelay`) draws the
uniforms of a block the same way, one per message, but maps each when it is about to be
read: :meth:`LinkRows.prepare` writes the next value of each server's row from its next
uniform, in the band of that server's distance to the car.
"""

from __future__ import annotations

import math

import numpy as np

from emcsim.network.delays import BandedDelay
from emcsim.seed_words import indexed_stream

__all__ = ["LinkRows"]


class LinkRows:
    """One direction's link latencies of ``n`` servers (s; ``inf`` when lost).

    Parameters
    ----------
    seed : int
        The episode seed.
    name : str
        ``"uplink"`` or ``"downlink"``: the streams ``(name, i)``.
    n : int
        Servers.
    profile : delay model or None
        Draws ``profile.sample(rng, SIZE)`` (:mod:`emcsim.network.delays`); None is the
        ideal channel.
    positions : ndarray, shape (n, 2), optional
        The servers' positions (the frame of the car's positions); needed with distance
        bands.
    """

    SIZE = 256

    def __init__(self, seed: int, name: str, n: int, profile,
                 positions: np.ndarray | None = None) -> None:
        self.seed, self.name, self.profile = seed, name, profile
        self.buf = np.zeros((n, self.SIZE))
        self.pos = np.zeros(n, dtype=np.int64)
        self.end = np.zeros(n, dtype=np.int64)
        self._rngs: list[np.random.Generator | None] = [None] * n
        #: the rows' values depend on the distance to the car (:meth:`prepare`)
        self.banded = isinstance(profile, BandedDelay)
        if self.banded:
            if positions is None:
                raise ValueError("positions: None with distance bands; allowed: the "
                                 "servers' positions, shape (n, 2)")
            self._u = np.zeros((n, self.SIZE))
            self._xy = np.asarray(positions, dtype=np.float64).reshape(n, 2)

    def refill(self, i: int) -> None:
        """Row ``i``'s next block (the row must be empty: every value was read)."""
        if self.profile is not None:
            rng = self._rngs[i]
            if rng is None:  # created at the first draw: a server no agent reaches costs
                rng = self._rngs[i] = indexed_stream(self.seed, self.name, i)  # nothing
            if self.banded:
                self._u[i] = rng.random(self.SIZE)  # mapped by prepare()
            else:
                self.buf[i] = self.profile.sample(rng, self.SIZE)
        self.pos[i] = 0
        self.end[i] = self.SIZE

    def prepare(self, servers, x: float, y: float) -> None:
        """With distance bands: the next value of each server's row in ``servers`` is its
        next uniform mapped in the band of its distance to ``(x, y)`` (refilling an empty
        row first); without bands nothing. Call it before a kernel reads those rows."""
        if not self.banded:
            return
        srv = np.asarray(servers, dtype=np.int64)
        if srv.size == 0:
            return
        for i in srv[self.pos[srv] >= self.end[srv]].tolist():
            self.refill(i)
        p = self.pos[srv]
        d = np.hypot(self._xy[srv, 0] - x, self._xy[srv, 1] - y)
        bands = self.profile.band(d)
        for b in np.unique(bands).tolist():
            sel = bands == b
            self.buf[srv[sel], p[sel]] = self.profile.quantile_in(b, self._u[srv[sel],
                                                                              p[sel]])

    def next(self, i: int, x: float = math.nan, y: float = math.nan) -> float:
        """Server ``i``'s next latency (s); with distance bands, for a car at ``(x, y)``."""
        if self.banded:
            if math.isnan(x) or math.isnan(y):
                raise ValueError("x, y: not given with distance bands; allowed: the car's "
                                 "position")
            self.prepare([i], x, y)
        elif self.pos[i] >= self.end[i]:
            self.refill(i)
        p = int(self.pos[i])
        self.pos[i] = p + 1
        return float(self.buf[i, p])
