"""Tests of the named random streams."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from emcsim.rng import purpose_key, seed_sequence, stream


def test_reproducible() -> None:
    a = stream(7, "agent", 0).random(100)
    b = stream(7, "agent", 0).random(100)
    np.testing.assert_array_equal(a, b)


def test_purpose_key_is_sha256_prefix() -> None:
    expected = int.from_bytes(hashlib.sha256(b"agent").digest()[:4], "little")
    assert purpose_key("agent") == expected
    assert purpose_key("agent") != purpose_key("server")


@pytest.mark.parametrize(("a", "b"), [
    ((7, "agent", 0), (7, "agent", 1)),
    ((7, "agent", 0), (7, "server", 0)),
    ((7, "agent", 0), (8, "agent", 0)),
    ((7, "agent"), (7, "agent", 0)),
    ((7, "agent", 0, 1), (7, "agent", 1, 0)),
])
def test_different_streams(a: tuple, b: tuple) -> None:
    x = stream(*a).random(50)
    y = stream(*b).random(50)
    assert not np.array_equal(x, y)
    # And not merely shifted copies of one another.
    assert not np.isin(x, stream(*b).random(5000)).any()


def test_independent_of_creation_order() -> None:
    first = [stream(3, name, i).random(20) for name in ("agent", "server") for i in range(3)]
    names = [(name, i) for name in ("agent", "server") for i in range(3)]
    # Create in reverse order, and interleave other draws.
    other: dict[tuple[str, int], np.ndarray] = {}
    for name, i in reversed(names):
        stream(3, "noise", i).random(1000)
        other[(name, i)] = stream(3, name, i).random(20)
    for (name, i), arr in zip(names, first, strict=True):
        np.testing.assert_array_equal(other[(name, i)], arr)


def test_stream_is_pcg64_of_seed_sequence() -> None:
    ss = seed_sequence(5, "placement", 2)
    assert ss.entropy == 5 and ss.spawn_key == (purpose_key("placement"), 2)
    g = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        entropy=5, spawn_key=(purpose_key("placement"), 2))))
    np.testing.assert_array_equal(stream(5, "placement", 2).random(10), g.random(10))


def test_roughly_uniform() -> None:
    u = stream(0, "agent", 0).random(200_000)
    assert abs(u.mean() - 0.5) < 4 * (1 / 12) ** 0.5 / 200_000**0.5
    assert u.min() >= 0.0 and u.max() < 1.0


@pytest.mark.parametrize("seed", [-1, -(2**40)])
def test_negative_seed_refused(seed: int) -> None:
    with pytest.raises(ValueError, match="seed"):
        stream(seed, "agent", 0)
    with pytest.raises(ValueError, match="negative"):
        seed_sequence(seed, "agent")


def test_does_not_touch_global_state() -> None:
    # Reads (never seeds) the legacy global generator to show that it is left alone.
    state = np.random.get_state()[1].copy()  # noqa: NPY002
    stream(1, "agent", 0).random(10)
    np.testing.assert_array_equal(np.random.get_state()[1], state)  # noqa: NPY002


_EDGES = [0, 1, 2**32 - 1, 2**32, 2**32 + 1, 2**63 - 1]


def test_indexed_stream_is_numpys_seed_sequence() -> None:
    """The compiled copy of SeedSequence's mixing gives numpy's state words and so the same
    generator as :func:`stream`: on random seeds, names and indices (seed 20261224) and on
    the edges of the 32-bit words (0, 2**32 - 1, 2**32, 2**63 - 1) in both places."""
    from emcsim.rng import MAX_SEED
    from emcsim.seed_words import _state, indexed_stream

    rs = np.random.default_rng(20261224)
    cases = [(s, f"e{k}", i) for k, s in enumerate(_EDGES) for i in _EDGES]
    for _ in range(400):
        s = int(rs.integers(0, MAX_SEED)) if rs.random() < 0.5 else int(rs.integers(0, 100))
        i = int(rs.integers(0, MAX_SEED)) if rs.random() < 0.3 else int(rs.integers(0, 300))
        cases.append((s, f"name{int(rs.integers(0, 10**6))}", i))
    cases += [(3, "server", 7), (3, "uplink", 7), (3, "downlink", 0)]
    for s, name, i in cases:
        want = seed_sequence(s, name, i).generate_state(4, np.uint64)
        np.testing.assert_array_equal(_state(s, purpose_key(name), i), want)
        np.testing.assert_array_equal(indexed_stream(s, name, i).random(4),
                                      stream(s, name, i).random(4))
    gen = indexed_stream(5, "server", 1)  # numpy's own words for any other request
    np.testing.assert_array_equal(gen.bit_generator.seed_seq.generate_state(3),
                                  seed_sequence(5, "server", 1).generate_state(3))
    big = indexed_stream(5, "server", 2**64)  # outside the compiled words: numpy's path
    np.testing.assert_array_equal(big.random(3), stream(5, "server", 2**64).random(3))


def test_named_stream_is_numpys_seed_sequence() -> None:
    """The same for a stream without an index (spawn key ``(key,)``), seed 20261225."""
    from emcsim.rng import MAX_SEED
    from emcsim.seed_words import _state, named_stream

    rs = np.random.default_rng(20261225)
    cases = [(s, f"e{k}") for k, s in enumerate(_EDGES)]
    cases += [(int(rs.integers(0, MAX_SEED)) if rs.random() < 0.5 else int(rs.integers(0, 100)),
               f"name{int(rs.integers(0, 10**6))}") for _ in range(300)]
    cases += [(3, "placement"), (3, "capacity"), (0, "availability")]
    for s, name in cases:
        want = seed_sequence(s, name).generate_state(4, np.uint64)
        np.testing.assert_array_equal(_state(s, purpose_key(name), -1), want)
        np.testing.assert_array_equal(named_stream(s, name).random(4), stream(s, name).random(4))
    gen = named_stream(5, "placement")  # numpy's own words for any other request
    np.testing.assert_array_equal(gen.bit_generator.seed_seq.generate_state(3),
                                  seed_sequence(5, "placement").generate_state(3))
    for seed in (-1, 2**63, 1.0, True, "3"):  # refused as stream refuses them
        with pytest.raises((TypeError, ValueError)) as want:
            stream(seed, "placement")
        with pytest.raises(type(want.value), match=str(want.value).split(";")[0][:20]):
            named_stream(seed, "placement")


@pytest.mark.parametrize("seed", [-1, 2**63, 1.0, True, "3"])
def test_indexed_stream_refuses_seeds_as_stream_does(seed) -> None:
    from emcsim.seed_words import indexed_stream

    with pytest.raises((TypeError, ValueError)) as want:
        stream(seed, "server", 0)
    with pytest.raises(type(want.value), match=str(want.value).split(";")[0][:20]):
        indexed_stream(seed, "server", 0)


@pytest.mark.parametrize("seed, agent", [(0, 0), (7, 3), (2**63 - 1, 199)])
def test_the_cars_samples_are_the_same_however_their_stream_is_seeded(seed, agent) -> None:
    # standard MPC seeds the car's stream with numpy (no kernel to compile), E-MPC with the
    # compiled words: one generator
    from emcsim.config import Scenario
    from emcsim.sim.episode import local_samples

    sc = Scenario().with_overrides({"mpc.max_ticks": 50})
    a = local_samples(sc, seed, 1000, agent=agent, compiled=True)
    b = local_samples(sc, seed, 1000, agent=agent, compiled=False)
    assert a.shape == (50, sc.mpc.c) and np.array_equal(a, b)
