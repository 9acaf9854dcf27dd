"""Tests of the discrete Frechet kernel against independent implementations."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emcsim import frechet_distance
from emcsim.rng import stream


def recursive_frechet(P: np.ndarray, Q: np.ndarray) -> float:  # noqa: N803
    """Eiter & Mannila (1994), Table 1: the memoised recursion, in plain Python."""
    p = [tuple(map(float, v)) for v in P]
    q = [tuple(map(float, v)) for v in Q]

    def d(i: int, j: int) -> float:
        return math.hypot(p[i][0] - q[j][0], p[i][1] - q[j][1])

    @cache
    def c(i: int, j: int) -> float:
        if i == 0 and j == 0:
            return d(0, 0)
        if i > 0 and j == 0:
            return max(c(i - 1, 0), d(i, 0))
        if i == 0 and j > 0:
            return max(c(0, j - 1), d(0, j))
        return max(min(c(i - 1, j), c(i - 1, j - 1), c(i, j - 1)), d(i, j))

    return c(len(p) - 1, len(q) - 1)


def _couplings(n: int, m: int) -> Iterator[list[tuple[int, int]]]:
    """Every monotone coupling of 0..n-1 with 0..m-1 (steps (1,0), (0,1), (1,1))."""

    def walk(i: int, j: int, path: list[tuple[int, int]]) -> Iterator[list[tuple[int, int]]]:
        if (i, j) == (n - 1, m - 1):
            yield path
            return
        for di, dj in ((1, 0), (0, 1), (1, 1)):
            a, b = i + di, j + dj
            if a < n and b < m:
                yield from walk(a, b, [*path, (a, b)])

    yield from walk(0, 0, [(0, 0)])


def brute_force_frechet(P: np.ndarray, Q: np.ndarray) -> float:  # noqa: N803
    """Minimum over all monotone couplings of the largest coupled distance."""
    dist = np.hypot(P[:, None, 0] - Q[None, :, 0], P[:, None, 1] - Q[None, :, 1])
    return min(max(dist[i, j] for i, j in path) for path in _couplings(len(P), len(Q)))


def test_coupling_enumeration_counts_delannoy_numbers() -> None:
    # Sanity of the brute force itself: D(n-1, m-1) couplings (Delannoy numbers).
    delannoy = {(1, 1): 1, (2, 2): 3, (3, 3): 13, (4, 4): 63, (5, 5): 321, (3, 5): 41}
    for (n, m), count in delannoy.items():
        assert sum(1 for _ in _couplings(n, m)) == count


def _random_curves(seed: int, n_cases: int, max_size: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = stream(seed, "test-frechet")
    out = []
    for _ in range(n_cases):
        n, m = rng.integers(1, max_size + 1, 2)
        scale = rng.choice([1e-3, 1.0, 50.0])
        out.append((rng.normal(size=(n, 2)) * scale, rng.normal(size=(m, 2)) * scale))
    return out


@pytest.mark.parametrize(("P", "Q"), _random_curves(1, 400, 12))
def test_matches_recursive_definition(P: np.ndarray, Q: np.ndarray) -> None:  # noqa: N803
    expected = recursive_frechet(P, Q)
    assert frechet_distance(P, Q) == pytest.approx(expected, rel=1e-12, abs=1e-12)


_coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
_curve = st.integers(1, 12).flatmap(
    lambda n: st.lists(st.tuples(_coord, _coord), min_size=n, max_size=n))


@settings(max_examples=150, deadline=None)
@given(p=_curve, q=_curve)
def test_matches_recursive_definition_hypothesis(p: list[tuple[float, float]],
                                                 q: list[tuple[float, float]]) -> None:
    P, Q = np.array(p).reshape(-1, 2), np.array(q).reshape(-1, 2)
    assert frechet_distance(P, Q) == pytest.approx(recursive_frechet(P, Q), rel=1e-12,
                                                   abs=1e-12)


@pytest.mark.parametrize(("P", "Q"), _random_curves(2, 150, 5))
def test_matches_brute_force_over_couplings(P: np.ndarray, Q: np.ndarray) -> None:  # noqa: N803
    assert frechet_distance(P, Q) == pytest.approx(brute_force_frechet(P, Q), rel=1e-12,
                                                   abs=1e-12)


def test_parallel_segments() -> None:
    P = np.array([[0.0, 0.0], [1.0, 0.0]])
    Q = np.array([[0.0, 1.0], [1.0, 1.0]])
    assert frechet_distance(P, Q) == 1.0


def test_identical_curves() -> None:
    P = stream(3, "test-frechet").normal(size=(9, 2))
    assert frechet_distance(P, P.copy()) == 0.0


def test_curve_against_a_point_is_the_largest_distance() -> None:
    rng = stream(4, "test-frechet")
    P = rng.normal(size=(11, 2))
    q = rng.normal(size=(1, 2))
    expected = max(math.hypot(*(v - q[0])) for v in P)
    assert frechet_distance(P, q) == pytest.approx(expected, rel=1e-14)
    assert frechet_distance(q, P) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize(("P", "Q"), _random_curves(5, 100, 12))
def test_symmetry_and_endpoint_bound(P: np.ndarray, Q: np.ndarray) -> None:  # noqa: N803
    f = frechet_distance(P, Q)
    assert f == pytest.approx(frechet_distance(Q, P), rel=1e-14, abs=1e-300)
    ends = max(math.hypot(*(P[0] - Q[0])), math.hypot(*(P[-1] - Q[-1])))
    assert f >= ends * (1 - 1e-14)


def test_accepts_lists_and_ints() -> None:
    assert frechet_distance([[0, 0], [3, 0]], [[0, 4], [3, 4]]) == 4.0


@pytest.mark.parametrize("bad", [
    np.zeros((0, 2)), np.zeros(4), np.zeros((3, 3)), np.zeros((3, 1)), np.zeros((2, 2, 2)),
])
def test_bad_shapes_name_the_curve(bad: np.ndarray) -> None:
    good = np.zeros((3, 2))
    with pytest.raises(ValueError, match=r"^P: shape"):
        frechet_distance(bad, good)
    with pytest.raises(ValueError, match=r"^Q: shape"):
        frechet_distance(good, bad)


def test_reference_is_the_discrete_recursion_not_shapely() -> None:
    """On this case shapely 2.2's ``frechet_distance`` returns another value (0.8220...);
    the package follows the discrete Eiter-Mannila definition. Nothing is asserted about
    shapely."""
    P = np.array([[0.33919489278017356, 0.8744412014424732],
                  [0.41875301731404, 0.08204500601562204],
                  [0.9268052023585862, 0.6223133637152601]])
    Q = np.array([[0.11670985678100221, 0.11317416004642233],
                  [0.46593324116426427, 0.09208896568911618],
                  [0.6317521922027585, 0.6163837910949103],
                  [0.032081348618153704, 0.8074227810412945],
                  [0.7867947609394985, 0.9153082686153085],
                  [0.6703066467384771, 0.6928622323352233]])
    expected = recursive_frechet(P, Q)
    assert expected == pytest.approx(brute_force_frechet(P, Q), rel=1e-15)
    assert frechet_distance(P, Q) == pytest.approx(expected, rel=1e-12)


def test_repeated_vertices() -> None:
    # Duplicated vertices: a coupling may stay on a vertex, so nothing is gained or lost.
    P = np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0]])
    Q = np.array([[0.0, 1.0], [2.0, 1.0], [2.0, 1.0]])
    assert frechet_distance(P, Q) == pytest.approx(recursive_frechet(P, Q), rel=1e-15)
    assert frechet_distance(P, Q) == 1.0


def test_all_pairs_small_grid() -> None:
    # Exhaustive over every pair of 2-point curves on a 3x3 integer grid.
    pts = [np.array(p, dtype=float) for p in itertools.product(range(3), repeat=2)]
    for a, b, c, d in itertools.product(pts, repeat=4):
        P, Q = np.stack([a, b]), np.stack([c, d])
        assert frechet_distance(P, Q) == pytest.approx(brute_force_frechet(P, Q), rel=1e-15)
