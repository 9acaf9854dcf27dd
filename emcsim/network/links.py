"""Every server's link latencies as rows of one array, for kernels to draw from.

Server ``i``'s uplink (or downlink) latencies are the stream ``(name, i)`` of the episode
seed, drawn :data:`SIZE` at a time with the latency setting's
:meth:`~emcsim.network.radio.LatencySetting.sample`: row ``i`` of :attr:`LinkRows.buf`
holds its next values ``buf[i, pos[i]:end[i]]``. A numba kernel reads a value and advances
``pos[i]`` itself after :meth:`LinkRows.refill` made room (an empty row is refilled, so the
values are those of one ``sample`` call per block, in order). The ideal channel (no
profile) gives zeros and draws nothing.
"""

from __future__ import annotations

import numpy as np

from emcsim.rng import stream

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
    profile : LatencySetting or HarqProfile or None
        Draws ``profile.sample(rng, SIZE)``; None is the ideal channel.
    """

    SIZE = 256

    def __init__(self, seed: int, name: str, n: int, profile) -> None:
        self.seed, self.name, self.profile = seed, name, profile
        self.buf = np.zeros((n, self.SIZE))
        self.pos = np.zeros(n, dtype=np.int64)
        self.end = np.zeros(n, dtype=np.int64)
        self._rngs: list[np.random.Generator | None] = [None] * n

    def refill(self, i: int) -> None:
        """Row ``i``'s next block (the row must be empty: every value was read)."""
        if self.profile is not None:
            rng = self._rngs[i]
            if rng is None:  # created at the first draw: a server no agent reaches costs
                rng = self._rngs[i] = stream(self.seed, self.name, i)  # nothing
            self.buf[i] = self.profile.sample(rng, self.SIZE)
        self.pos[i] = 0
        self.end[i] = self.SIZE

    def next(self, i: int) -> float:
        """Server ``i``'s next latency (s)."""
        if self.pos[i] >= self.end[i]:
            self.refill(i)
        p = int(self.pos[i])
        self.pos[i] = p + 1
        return float(self.buf[i, p])
