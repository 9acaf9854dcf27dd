"""Tests of the HARQ profiles, latency settings and server coverage.

The expected probabilities are the paper's numbers (IV-B), written out here
independently of :mod:`emcsim.network.radio`: 5G NR mid-band delivers after
2, 6, 9, 11 ms with cumulative reliability 99 %, 99.9 %, 99.99 %, 99.999 %.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binomtest

from emcsim.config import WorldConfig
from emcsim.network.placement import place_uniform, place_voronoi
from emcsim.network.radio import (
    LATENCY_SETTINGS,
    PROFILE_A,
    PROFILE_B,
    Coverage,
    HarqProfile,
)
from emcsim.rng import stream
from emcsim.world.maps import Map, generate_map, signed_distance_raster

LATENCIES = (0.002, 0.006, 0.009, 0.011)
EXPECTED = {
    "A": ((0.99, 0.009, 0.0009, 0.00009), 0.00001),
    "B": ((0.90, 0.09, 0.009, 0.0009), 0.0001),
}
N_SAMPLES = 200_000
LEVEL = 0.999  # two-sided Clopper-Pearson confidence level


@pytest.mark.parametrize("profile", [PROFILE_A, PROFILE_B], ids=["A", "B"])
def test_profile_matches_paper(profile: HarqProfile) -> None:
    probs, loss = EXPECTED[profile.name]
    assert profile.latencies_s == pytest.approx(LATENCIES, abs=1e-15)
    assert profile.probs == pytest.approx(probs, abs=1e-15)
    assert profile.loss == pytest.approx(loss, abs=1e-15)


@pytest.mark.parametrize("name", ["A", "B"])
def test_sampling_reproduces_probabilities(name: str) -> None:
    """Each outcome's count lies in the 99.9 % Clopper-Pearson interval of its probability."""
    profile = {"A": PROFILE_A, "B": PROFILE_B}[name]
    probs, loss = EXPECTED[name]
    x = profile.sample(stream(12345, "test-harq", ord(name)), N_SAMPLES)
    assert x.shape == (N_SAMPLES,)
    outcomes = [*zip(LATENCIES, probs, strict=True), (np.inf, loss)]
    counted = 0
    for value, p in outcomes:
        k = int(np.count_nonzero(x == value))
        counted += k
        ci = binomtest(k, N_SAMPLES, p).proportion_ci(confidence_level=LEVEL, method="exact")
        assert ci.low <= p <= ci.high, (value, k, p, ci)
    assert counted == N_SAMPLES  # nothing else is ever drawn


def test_sample_consumes_one_uniform_per_message() -> None:
    a = stream(3, "test-harq-u")
    b = stream(3, "test-harq-u")
    PROFILE_B.sample(a, 17)
    b.random(17)
    assert a.random() == b.random()
    one = PROFILE_A.sample(stream(3, "x"))
    assert isinstance(one, float)


def test_sample_inverse_cdf_boundaries() -> None:
    class Fixed:
        def __init__(self, u: np.ndarray) -> None:
            self.u = u

        def random(self, size: object = None) -> np.ndarray:
            return self.u

    p = HarqProfile("t", (1.0, 2.0), (0.5, 0.25), 0.25)
    u = np.array([0.0, 0.4999, 0.5, 0.7499, 0.75, 0.999999])
    out = p.sample(Fixed(u), u.shape)  # type: ignore[arg-type]
    np.testing.assert_array_equal(out, [1.0, 1.0, 2.0, 2.0, np.inf, np.inf])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"latencies_s": (0.002, 0.006), "probs": (1.0,), "loss": 0.0}, "probs"),
        ({"latencies_s": (0.002, 0.006), "probs": (1.1, -0.1), "loss": 0.0}, "probs"),
        ({"latencies_s": (0.006, 0.002), "probs": (0.5, 0.5), "loss": 0.0}, "latencies_s"),
        ({"latencies_s": (0.002, 0.002), "probs": (0.5, 0.5), "loss": 0.0}, "latencies_s"),
        ({"latencies_s": (-0.001, 0.002), "probs": (0.5, 0.5), "loss": 0.0}, "latencies_s"),
        ({"latencies_s": (), "probs": (), "loss": 1.0}, "latencies_s"),
        ({"latencies_s": (0.002,), "probs": (0.9,), "loss": 0.05}, "probs"),
        ({"latencies_s": (0.002,), "probs": (0.9,), "loss": -0.1}, "loss"),
    ],
)
def test_invalid_profile_names_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field}: .*allowed"):
        HarqProfile(name="bad", **kwargs)


def test_user_profile_and_settings() -> None:
    mm = HarqProfile("mmWave", (0.0005, 0.0015), (0.99, 0.0099), 0.0001)
    assert mm.reliability == pytest.approx(0.9999)
    s = LATENCY_SETTINGS
    assert sorted(s) == [0, 1, 2, 3, 4]
    assert s[0].profile is None and s[0].coverage_range is None and s[0].ideal
    assert (s[1].profile, s[1].coverage_range) == (PROFILE_A, 0.4)
    assert (s[2].profile, s[2].coverage_range) == (PROFILE_B, 0.2)
    assert (s[3].profile, s[3].coverage_range) == (PROFILE_A, 0.2)
    assert (s[4].profile, s[4].coverage_range) == (PROFILE_B, 0.4)
    g = stream(0, "t")
    np.testing.assert_array_equal(s[0].sample(g, 5), np.zeros(5))
    h = stream(0, "t")
    h.random(5)
    assert g.random() == h.random()


def _box_map(obstacles: list[tuple[float, float, float, float]], resolution: int = 64) -> Map:
    obs = np.array(obstacles, dtype=np.float64).reshape(-1, 4)
    sdf = signed_distance_raster(obs, resolution)
    return Map(0, obs, np.array([0.05, 0.05]), np.array([0.95, 0.95]), sdf, resolution, 0)


def test_coverage_blocked_by_box() -> None:
    server = np.array([[0.2, 0.5]])
    agent = (0.6, 0.5)
    blocked = Coverage(_box_map([(0.35, 0.45, 0.45, 0.55)]), server, 0.5, resolution=64)
    assert not blocked.exact_covers(0, *agent)
    assert blocked.covering(*agent).size == 0
    # Above the box the segment is clear.
    assert blocked.exact_covers(0, 0.6, 0.7)
    np.testing.assert_array_equal(blocked.covering(0.6, 0.7), [0])
    free = Coverage(_box_map([]), server, 0.5, resolution=64)
    assert free.exact_covers(0, *agent)
    np.testing.assert_array_equal(free.covering(*agent), [0])
    # Out of range: distance 0.7 > 0.5.
    assert not free.exact_covers(0, 0.9, 0.5)
    assert free.covering(0.9, 0.5).size == 0


def test_coverage_several_servers_sorted_int64() -> None:
    servers = np.array([[0.8, 0.8], [0.1, 0.1], [0.5, 0.5]])
    cov = Coverage(_box_map([]), servers, 0.45, resolution=32)
    got = cov.covering(0.3, 0.3)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, [1, 2])
    assert cov.raster.shape == (3, 32, 32)


def test_coverage_none_covers_everywhere() -> None:
    m = _box_map([(0.35, 0.45, 0.45, 0.55)])
    cov = Coverage(m, np.array([[0.2, 0.5], [0.9, 0.9]]), None, resolution=16)
    np.testing.assert_array_equal(cov.covering(0.6, 0.5), [0, 1])
    assert cov.exact_covers(0, 0.6, 0.5)
    assert cov.raster.all()


def test_coverage_bad_range() -> None:
    with pytest.raises(ValueError, match="^coverage_range"):
        Coverage(_box_map([]), np.array([[0.5, 0.5]]), 0.0)


@pytest.mark.parametrize("coverage_range", [0.2, 0.4])
def test_raster_agrees_with_exact_on_map_160(coverage_range: float) -> None:
    """Raster lookup vs exact shapely test: disagreement (per server-point pair) < 2 %."""
    m = generate_map(WorldConfig(map_id=160))
    servers = place_voronoi(m, 20, stream(160, "placement"))
    cov = Coverage(m, servers, coverage_range, resolution=128)
    pts = place_uniform(m, 500, stream(160, "test-coverage"))
    disagree = 0
    for x, y in pts:
        got = np.zeros(len(servers), dtype=bool)
        got[cov.covering(x, y)] = True
        exact = np.array([cov.exact_covers(i, x, y) for i in range(len(servers))])
        disagree += int(np.count_nonzero(got != exact))
    assert disagree / (len(pts) * len(servers)) < 0.02
    # At cell centres the raster is exact by construction.
    r = cov.resolution
    for ix, iy in [(10, 10), (64, 64), (100, 30), (5, 120)]:
        x, y = (ix + 0.5) / r, (iy + 0.5) / r
        for i in range(len(servers)):
            assert bool(cov.raster[i, iy, ix]) == cov.exact_covers(i, x, y)
