"""Named, explicit random streams.

Every random draw in emcsim comes from a :class:`numpy.random.Generator` that is
derived from one root seed by a *name*: ``stream(seed, "agent", 0)`` is the
stream of agent 0's local samples, ``stream(seed, "server", 3)`` the stream of
server 3, and so on. Names are hashed to stable integers (SHA-256, not Python's
salted ``hash``), so a stream is the same on every machine, process and worker
count. Nothing in emcsim seeds a global generator.

Because MPC and E-MPC episodes with the same seed draw the agent's local
samples from the same named stream, they see common random numbers: any
difference between them is caused by the edge, not by sampling noise.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache

import numpy as np

__all__ = ["MAX_SEED", "check_seed", "purpose_key", "seed_sequence", "stream"]

#: The largest seed: replication seeds are stored as SQLite INTEGERs (signed 64 bits).
MAX_SEED = 2**63 - 1


@lru_cache(maxsize=256)
def purpose_key(name: str) -> int:
    """Return a stable 32-bit integer for a stream name.

    Parameters
    ----------
    name : str
        Purpose of the stream, e.g. ``"agent"`` or ``"placement"``.

    Returns
    -------
    int
        The first four bytes of the SHA-256 digest of ``name``.
    """
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")


def check_seed(seed: int) -> None:
    """Refuse a root seed that is not an integer in ``[0, MAX_SEED]``: a ``bool``, a float or
    a string raises TypeError, a value outside ValueError."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise TypeError(f"seed: {seed!r} is not an integer; allowed: an integer in [0, "
                        "2**63 - 1]")
    if seed < 0:
        raise ValueError(f"seed: {seed} is negative; a seed must be >= 0")
    if seed > MAX_SEED:
        raise ValueError(f"seed: {seed} is out of range; allowed: at most 2**63 - 1 = "
                         f"{MAX_SEED}")


def seed_sequence(seed: int, name: str, *index: int) -> np.random.SeedSequence:
    """Return the :class:`~numpy.random.SeedSequence` of a named stream.

    Parameters
    ----------
    seed : int
        Root seed (the episode's replication seed), in ``[0, MAX_SEED]``; a ``bool``, a
        float or a string raises TypeError, a value outside ValueError.
    name : str
        Purpose of the stream.
    *index : int
        Further integers that tell streams of one purpose apart (agent id,
        server id, ...).
    """
    check_seed(seed)
    return np.random.SeedSequence(entropy=seed, spawn_key=(purpose_key(name), *index))


def stream(seed: int, name: str, *index: int) -> np.random.Generator:
    """Return the generator of a named stream (PCG64).

    Examples
    --------
    >>> a = stream(7, "agent", 0).integers(0, 1000, 3)
    >>> b = stream(7, "agent", 0).integers(0, 1000, 3)
    >>> bool((a == b).all())
    True
    """
    return np.random.Generator(np.random.PCG64(seed_sequence(seed, name, *index)))
