"""The generator of a stream with one index or none, seeded by a compiled copy of numpy's
``SeedSequence`` (the streams an episode creates by the dozen: a server's samples, its
uplink and downlink latencies, its background work; the car's samples, the servers'
placement and capacities).

:func:`emcsim.rng.stream` builds ``SeedSequence(entropy=seed, spawn_key=(key, i))`` and a
``PCG64`` from it: about 11 us, of which 5 us are numpy's Python-level coercion of the
entropy and 3.4 us its ``generate_state``; the arithmetic itself is a few dozen 32-bit
multiplications. An E-MPC episode of 20 servers creates about 45 such streams (4 % of the
episode). :func:`indexed_stream` computes the same state words in a numba kernel, numpy's
algorithm word for word (``numpy/random/bit_generator.pyx``: ``_coerce_to_uint32_array``,
``get_assembled_entropy``, ``mix_entropy`` with ``hashmix`` and ``mix``, pool size 4, and
``generate_state(4, np.uint64)``; numpy keeps ``SeedSequence``'s output stable under its
stream-compatibility policy), and hands them to numpy's own ``PCG64`` through numpy's
``ISeedSequence`` interface: the generator is numpy's, seeded with the same words, 2 us in
all. ``tests/test_rng.py`` compares it with :func:`emcsim.rng.stream` on random seeds,
names and indices, the words' edges included (0, 2**32 - 1, 2**32, 2**63 - 1).
"""

from __future__ import annotations

import numpy as np
from numpy.random.bit_generator import ISeedSequence

from emcsim._jit import nb
from emcsim.rng import MAX_SEED, check_seed, purpose_key, seed_sequence

__all__ = ["indexed_stream", "named_stream"]

_M32 = np.uint64(0xFFFFFFFF)
_INIT_A = np.uint64(0x43B0D7E5)
_MULT_A = np.uint64(0x931E8875)
_INIT_B = np.uint64(0x8B51F9DD)
_MULT_B = np.uint64(0x58F38DED)
_MIX_L = np.uint64(0xCA01F9DD)
_MIX_R = np.uint64(0x4973F715)
_SHIFT = np.uint64(16)
_HI = np.uint64(32)
_POOL = 4


@nb.njit(cache=True)
def _words_of(v: int, out: np.ndarray, n: int) -> int:
    """``_int_to_uint32_array(v)`` (``v >= 0``) appended at ``out[n:]``; the new length."""
    u = np.uint64(v)
    out[n] = u & _M32  # 0 is one word
    n += 1
    u = u >> _HI
    while u > np.uint64(0):
        out[n] = u & _M32
        n += 1
        u = u >> _HI
    return n


@nb.njit(cache=True, inline="always")
def _hashmix(v, h, mult):
    """numpy's ``hashmix`` of the word ``v`` with the running constant ``h`` (multiplier
    ``mult``): the mixed word and the next constant."""
    v ^= h
    h = (h * mult) & _M32
    v = (v * h) & _M32
    return v ^ (v >> _SHIFT), h


@nb.njit(cache=True, inline="always")
def _mix(x, y):
    """numpy's ``mix`` of two words."""
    r = ((_MIX_L * x) - (_MIX_R * y)) & _M32  # modulo 2**32 (unsigned wrap, then the mask)
    return r ^ (r >> _SHIFT)


@nb.njit(cache=True)
def _state(seed: int, key: int, index: int) -> np.ndarray:
    """``SeedSequence(entropy=seed, spawn_key=(key, index)).generate_state(4, np.uint64)``;
    ``index < 0``: ``spawn_key=(key,)``."""
    entropy = np.zeros(_POOL + 6, dtype=np.uint64)  # 32-bit words
    n = _words_of(seed, entropy, 0)
    n = _words_of(key, entropy, max(n, _POOL))  # a spawn key: the run entropy padded to 4
    if index >= 0:
        n = _words_of(index, entropy, n)
    mixer = np.zeros(_POOL, dtype=np.uint64)
    h = _INIT_A
    for i in range(_POOL):  # mix_entropy
        mixer[i], h = _hashmix(entropy[i], h, _MULT_A)
    for s in range(_POOL):
        for d in range(_POOL):
            if s != d:
                v, h = _hashmix(mixer[s], h, _MULT_A)
                mixer[d] = _mix(mixer[d], v)
    for s in range(_POOL, n):
        for d in range(_POOL):
            v, h = _hashmix(entropy[s], h, _MULT_A)
            mixer[d] = _mix(mixer[d], v)
    out = np.empty(4, dtype=np.uint64)  # generate_state: 8 words, little-endian pairs
    h = _INIT_B
    lo = np.uint64(0)
    for k in range(8):
        v, h = _hashmix(mixer[k % _POOL], h, _MULT_B)
        if k % 2 == 0:
            lo = v
        else:
            out[k // 2] = lo | (v << _HI)
    return out


class _Words(ISeedSequence):
    """The state words of one stream, as numpy's bit generators ask a seed sequence for
    them; any other request is answered by numpy's own ``SeedSequence``."""

    __slots__ = ("index", "name", "seed", "words")

    def __init__(self, seed: int, name: str, index: int | None, words: np.ndarray) -> None:
        self.seed, self.name, self.index, self.words = seed, name, index, words

    def generate_state(self, n_words: int, dtype=np.uint32) -> np.ndarray:
        if n_words == 4 and dtype is np.uint64:
            return self.words.copy()
        index = () if self.index is None else (self.index,)
        return seed_sequence(self.seed, self.name, *index).generate_state(n_words, dtype)


def indexed_stream(seed: int, name: str, index: int) -> np.random.Generator:
    """:func:`emcsim.rng.stream` ``(seed, name, index)``, the same generator, seeded by
    compiled arithmetic.

    Parameters
    ----------
    seed : int
        Root seed, in ``[0, MAX_SEED]`` (checked as :func:`emcsim.rng.seed_sequence` does).
    name : str
        Purpose of the stream.
    index : int
        The one further integer (server id, ...), ``>= 0``.

    Examples
    --------
    >>> from emcsim.rng import stream
    >>> bool((indexed_stream(7, "server", 3).random(4) == stream(7, "server", 3).random(4)).all())
    True
    """
    check_seed(seed)
    if isinstance(index, bool) or not isinstance(index, int | np.integer) or not (
            0 <= index <= MAX_SEED):
        return np.random.Generator(np.random.PCG64(seed_sequence(seed, name, index)))
    words = _state(int(seed), purpose_key(name), int(index))
    return np.random.Generator(np.random.PCG64(_Words(seed, name, index, words)))


def named_stream(seed: int, name: str) -> np.random.Generator:
    """:func:`emcsim.rng.stream` ``(seed, name)`` (no index), the same generator, seeded by
    compiled arithmetic (:func:`indexed_stream`).

    Examples
    --------
    >>> from emcsim.rng import stream
    >>> bool((named_stream(7, "placement").random(4) == stream(7, "placement").random(4)).all())
    True
    """
    check_seed(seed)
    words = _state(int(seed), purpose_key(name), -1)
    return np.random.Generator(np.random.PCG64(_Words(seed, name, None, words)))
