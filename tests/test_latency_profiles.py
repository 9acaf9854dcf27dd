"""Latency profiles as data (issue 23, item 3): the file format, the shipped delta0-delta4,
the empirical distributions' draws, distance bands, and the refusals.

The expected values are the paper's numbers (IV-B, V-B) and each test file's own numbers,
written out here; the shipped files must reproduce the records written before profiles
existed (tests/data/golden_anytime.json, tests/data/make_golden.py) bit for bit.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chisquare

from emcsim import Scenario, load_scenario, run_episode
from emcsim.cli import main
from emcsim.config import ConfigError
from emcsim.network.delays import BandedDelay, HarqProfile, HistogramDelay, SampleDelay
from emcsim.network.links import LinkRows
from emcsim.network.profiles import (
    LATENCY_SETTINGS,
    load_profile,
    network_setting,
    parse_profile,
    shipped_profile,
)
from emcsim.rng import stream

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[1]
P_MIN = 1e-3  # a chi-square test fails below this p-value (fixed seeds: deterministic)

#: The paper's settings (V-B, IV-B): profile, reach in map units.
PAPER = {1: ("A", 0.4), 2: ("B", 0.2), 3: ("A", 0.2), 4: ("B", 0.4)}
LADDER = {"A": ((0.99, 0.009, 0.0009, 0.00009), 0.00001),
          "B": ((0.9, 0.09, 0.009, 0.0009), 0.0001)}


def _write(tmp: Path, text: str, name: str = "p.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


# -- the shipped files --------------------------------------------------------------------

def test_shipped_files_are_the_papers_settings() -> None:
    d0 = LATENCY_SETTINGS[0]
    assert d0.ideal and d0.coverage_range is None and d0.guard(0.002) == 0.0
    for k, (name, reach) in PAPER.items():
        s = load_profile(shipped_profile(k))
        assert s == LATENCY_SETTINGS[k]
        probs, loss = LADDER[name]
        for d in (s.uplink, s.downlink):
            assert isinstance(d, HarqProfile) and d.name == name
            assert d.latencies_s == (0.002, 0.006, 0.009, 0.011)  # exactly: bit for bit
            assert d.probs == probs and d.loss == loss
        assert s.coverage_range == reach and s.guard_s is None
        assert s.guard(0.002) == 0.002  # network.downlink_guard_s, as before


def _golden(file: str, cell: int, seed: int) -> dict:
    cases = json.loads((DATA / "golden_anytime.json").read_text())
    return next(c for c in cases if (c["file"], c["cell"], c["seed"]) == (file, cell, seed))


@pytest.mark.parametrize("file, cell", [
    ("compute_capacity.toml", 1),  # delta0
    ("latency.toml", 0), ("latency.toml", 1), ("latency.toml", 2), ("latency.toml", 3),
    ("multi_agent_explicit.toml", 1),  # two cars, delta1
])
def test_shipped_files_reproduce_todays_records(file: str, cell: int) -> None:
    """Each golden case, with ``network.latency = k`` replaced by the shipped file of
    delta k, gives the record and trace written before profiles existed."""
    sys.path.insert(0, str(DATA))
    from make_golden import _digest
    from make_golden_speed import same_record

    case = _golden(file, cell, 0)
    base = Scenario.from_dict(case["scenario"])
    k = base.network.latency
    sc = base.with_overrides({"network.latency": 0,
                              "network.latency_profile": str(shipped_profile(k)),
                              "network.request_model": "anytime",
                              "network.agent_phase": "locked",
                              "network.request_samples": 0})
    r = run_episode(sc, seed=case["seed"], controller="empc", trace=True)
    rec = r.record()
    rec.pop("scenario_hash")
    assert same_record(json.loads(json.dumps(rec)), case["record"])
    assert _digest(r.trace) == case["trace"]


def test_other_units_give_the_same_draws(tmp_path: Path) -> None:
    """delta2 written in seconds and map units is the same setting, bit for bit."""
    p = _write(tmp_path, 'delay_unit = "s"\nlength_unit = "map"\ncoverage_range = 0.2\n'
               '[uplink]\nkind = "harq"\nname = "B"\ndelays = [0.002, 0.006, 0.009, 0.011]\n'
               'probs = [0.9, 0.09, 0.009, 0.0009]\nloss = 0.0001\n'
               '[downlink]\nkind = "harq"\nname = "B"\ndelays = [2e-3, 6e-3, 9e-3, 11e-3]\n'
               'probs = [0.9, 0.09, 0.009, 0.0009]\nloss = 0.0001\n')
    s = load_profile(p)
    d2 = LATENCY_SETTINGS[2]
    assert (s.uplink, s.downlink, s.coverage_range) == (d2.uplink, d2.downlink,
                                                         d2.coverage_range)


def test_a_scenario_without_a_profile_keeps_its_hash() -> None:
    # the default scenario's content hash on main before network.latency_profile existed
    assert Scenario().content_hash == "969bd14b9ae85ccb"


def test_a_profile_counts_by_its_bytes(tmp_path: Path) -> None:
    a = _write(tmp_path, shipped_profile(1).read_text(), "a.toml")
    b = _write(tmp_path, shipped_profile(1).read_text(), "b.toml")
    sa = Scenario().with_overrides({"network.latency_profile": str(a)})
    sb = Scenario().with_overrides({"network.latency_profile": str(b)})
    assert sa.content_hash == sb.content_hash != Scenario().content_hash
    b.write_text(b.read_text().replace("coverage_range = 4.0", "coverage_range = 5.0"))
    assert Scenario().with_overrides({"network.latency_profile": str(b)}).content_hash \
        != sa.content_hash
    assert sb.content_hash != sa.content_hash  # the same object reads the file again


def test_a_scenario_with_no_file_keeps_its_hash_and_equals_a_fresh_one() -> None:
    sc = Scenario().with_overrides({"mpc.c": 20})
    first = sc.content_hash
    assert sc.content_hash == first == Scenario().with_overrides({"mpc.c": 20}).content_hash
    assert sc == Scenario().with_overrides({"mpc.c": 20}) and "_content_hash" not in repr(sc)


# -- empirical distributions: chi-square against the file's own numbers ------------------

HIST = '''delay_unit = "ms"
[link]
kind = "histogram"
edges = [1, 2, 3, 5, 8, 20]
counts = [120, 480, 250, 100, 50]
loss = 0.002
'''


def test_histogram_draws_pass_a_chi_square_test(tmp_path: Path) -> None:
    """Draws through the episode's link rows fall into the file's bins (and their halves:
    uniform within a bin) in the file's proportions, and ``loss`` of them are lost."""
    s = load_profile(_write(tmp_path, HIST))
    assert isinstance(s.uplink, HistogramDelay) and s.uplink is s.downlink
    edges_ms = np.array([1, 2, 3, 5, 8, 20], dtype=float)
    counts = np.array([120, 480, 250, 100, 50], dtype=float)
    p_bins = counts / counts.sum() * (1 - 0.002)
    rows = LinkRows(7, "uplink", 1, s.uplink)
    n = 256 * 400
    x = np.array([rows.next(0) for _ in range(n)])
    assert np.count_nonzero(np.isinf(x)) == pytest.approx(0.002 * n, abs=4 * math.sqrt(
        0.002 * n))
    ms = x[np.isfinite(x)] * 1000
    assert ms.min() >= 1 and ms.max() <= 20
    halves = np.sort(np.concatenate([edges_ms, (edges_ms[:-1] + edges_ms[1:]) / 2]))
    observed = np.concatenate([np.histogram(ms, halves)[0], [np.count_nonzero(np.isinf(x))]])
    expected = np.concatenate([np.repeat(p_bins / 2, 2), [0.002]]) * n
    assert chisquare(observed, expected).pvalue > P_MIN


def test_sample_draws_pass_a_chi_square_test(tmp_path: Path) -> None:
    """A CSV of measured delays: each value drawn in proportion to how often it was
    measured."""
    values = [3.5] * 10 + [4.0] * 30 + [6.5] * 5 + [12.0] * 5
    (tmp_path / "drive.csv").write_text("t_s,delay_ms\n" + "".join(
        f"{i * 0.1:.1f},{v}\n" for i, v in enumerate(values)))
    s = load_profile(_write(tmp_path, 'delay_unit = "ms"\n[link]\nkind = "samples"\n'
                                      'csv = "drive.csv"\ncolumn = "delay_ms"\n'))
    assert isinstance(s.uplink, SampleDelay) and len(s.uplink.values_s) == 50
    x = s.uplink.sample(stream(3, "test-samples"), 100_000) * 1000
    distinct = [3.5, 4.0, 6.5, 12.0]
    observed = [np.count_nonzero(np.isclose(x, v)) for v in distinct]
    assert sum(observed) == len(x)
    assert chisquare(observed, np.array([10, 30, 5, 5]) / 50 * len(x)).pvalue > P_MIN


def test_harq_draws_through_a_profile_pass_a_chi_square_test(tmp_path: Path) -> None:
    s = load_profile(_write(tmp_path, 'delay_unit = "us"\n[link]\nkind = "harq"\n'
                                      'delays = [500, 1500]\nprobs = [0.8, 0.15]\n'
                                      'loss = 0.05\n'))
    x = s.uplink.sample(stream(4, "test-harq-file"), 50_000)
    observed = [np.count_nonzero(x == 0.0005), np.count_nonzero(x == 0.0015),
                np.count_nonzero(np.isinf(x))]
    assert sum(observed) == len(x)
    assert chisquare(observed, np.array([0.8, 0.15, 0.05]) * len(x)).pvalue > P_MIN


# -- distance bands ---------------------------------------------------------------------

BANDS = '''delay_unit = "ms"
length_unit = "m"
coverage_range = 4.0
[link]
[[link.bands]]
up_to = 2.0
kind = "ideal"
[[link.bands]]
kind = "harq"
delays = [5]
probs = [0.0]
loss = 1.0
'''


def test_bands_pick_the_model_of_the_distance(tmp_path: Path) -> None:
    s = load_profile(_write(tmp_path, BANDS))
    b = s.uplink
    assert isinstance(b, BandedDelay) and b.upper == (0.2, math.inf)
    assert b.band(np.array([0.0, 0.2, 0.2000001, 5.0])).tolist() == [0, 0, 1, 1]
    rows = LinkRows(1, "uplink", 2, b, np.array([[0.0, 0.0], [0.5, 0.0]]))
    rows.prepare(np.array([0, 1]), 0.1, 0.0)  # 0.1 from server 0, 0.4 from server 1
    assert rows.buf[0, 0] == 0.0 and math.isinf(rows.buf[1, 0])


def test_bands_of_one_model_are_that_model_bit_for_bit(tmp_path: Path) -> None:
    """Bands change the mapping of a message's uniform, not the stream: delta1 split into
    two identical bands gives delta1's records."""
    harq = ('kind = "harq"\nname = "A"\ndelays = [2, 6, 9, 11]\n'
            'probs = [0.99, 0.009, 0.0009, 0.00009]\nloss = 0.00001\n')
    p = _write(tmp_path, 'delay_unit = "ms"\ncoverage_range = 4.0\n[link]\n'
               '[[link.bands]]\nup_to = 1.5\n' + harq + '[[link.bands]]\n' + harq)
    assert load_profile(p).banded
    base = Scenario().with_overrides({"network.n_servers": 20, "mpc.max_ticks": 300})
    one = run_episode(base.with_overrides({"network.latency": 1}), 2, controller="empc")
    two = run_episode(base.with_overrides({"network.latency_profile": str(p)}), 2,
                      controller="empc")
    a, b = one.record(), two.record()
    a.pop("scenario_hash"), b.pop("scenario_hash")
    # NaN fields (the fleet's costs when no car reached) compare equal as JSON text
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["replies_in_time"] > 0


def test_a_far_band_that_loses_everything_loses_exactly_the_far_requests(
        tmp_path: Path) -> None:
    """Requests from beyond 2 m are lost on the uplink, the others arrive at once: the
    lost count equals the far (tick, server) pairs counted from the trace."""
    from emcsim.network.layout import fleet_for
    from emcsim.world.world import world_for

    p = _write(tmp_path, BANDS)
    sc = Scenario().with_overrides({"network.n_servers": 20, "mpc.max_ticks": 200,
                                    "network.latency_profile": str(p)})
    r = run_episode(sc, 5, controller="empc", trace=True)
    import simpy

    fleet = fleet_for(simpy.Environment(), sc, world_for(sc), 5)
    far = near = 0
    for x, y, _ in r.trace.poses[:r.ticks]:
        reach = fleet.reachable(x, y)
        d = np.hypot(*(fleet.positions[reach] - (x, y)).T)
        far += int(np.count_nonzero(d > 0.2))
        near += int(np.count_nonzero(d <= 0.2))
    assert far > 0 and near > 0
    assert r.uplink_lost == far and r.downlink_lost == 0 and r.replies_in_time == near


# -- refusals: one line, exit 2 -----------------------------------------------------------

def _scenario(tmp: Path, profile: str, extra: str = "") -> Path:
    _write(tmp, profile, "cells.toml")
    return _write(tmp, f'[network]\nn_servers = 2\nlatency_profile = "cells.toml"\n{extra}'
                       '[mpc]\nmax_ticks = 20\n', "sc.toml")


HARQ = 'delay_unit = "ms"\n[link]\nkind = "harq"\ndelays = [2, 6]\nprobs = [0.9, 0.1]\n'


@pytest.mark.parametrize("profile, extra, names", [
    (HARQ.replace("[2, 6]", "[-2, 6]"), "", ["cells.toml", "link.delays[0]", "-2", ">= 0"]),
    (HARQ.replace("[0.9, 0.1]", "[0.9, 0.05]"), "", ["link.probs", "sum(probs) + loss"]),
    (HIST.replace("[120, 480, 250, 100, 50]", "[0, 0, 0, 0, 0]"), "",
     ["link.counts", "no mass"]),
    (HIST.replace("counts = [120, 480, 250, 100, 50]", "probs = [0.2, 0.2, 0.2, 0.2, 0.1]"),
     "", ["link.probs", "sum(probs) + loss", "0.902"]),
    (HARQ.replace('"ms"', '"min"'), "", ["delay_unit", "'min'", "'ms'"]),
    (HARQ + "jitter = 1\n", "", ["link.jitter", "unknown key", "delays"]),
    (HARQ.replace("[link]", "[uplink]"), "", ["downlink", "missing"]),
    (BANDS.replace("[[link.bands]]\nkind", "[[link.bands]]\nup_to = 3.0\nkind"), "",
     ["link.bands", "end at 3 m", "coverage_range = 4 m"]),
    (BANDS.replace("[[link.bands]]\nkind", "[[link.bands]]\nup_to = 4.0\nkind"),
     "coverage_range = 0.5\n", ["network.coverage_range", "0.5", "end at 0.4",
                                 "within the bands"]),
    (HARQ + "", "latency = 1\n", ["network.latency", "latency_profile"]),
    (HARQ.replace('"ms"\n', '"ms"\nguard = 1.0\n'), "downlink_guard_s = 0.003\n",
     ["network.downlink_guard_s", "0.003", "guard in one place"]),
    ('delay_unit = "ms"\n[link]\nkind = "samples"\ncsv = "../x.csv"\n', "",
     ["link.csv", "inside"]),
    ('delay_unit = "ms"\n[link\n', "", ["cells.toml", "malformed TOML"]),
])
def test_malformed_profiles_are_refused_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], profile: str, extra: str,
        names: list[str]) -> None:
    sc = _scenario(tmp_path, profile, extra)
    rc = main(["run", str(sc), "--episodes", "1", "--quiet"])
    _, err = capsys.readouterr()
    assert rc == 2 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    for n in names:
        assert n in lines[0], (n, lines[0])


def test_a_bad_csv_value_is_refused_with_its_row(tmp_path: Path) -> None:
    (tmp_path / "m.csv").write_text("delay_ms\n3.1\n2.9\n-0.4\n")
    p = _write(tmp_path, 'delay_unit = "ms"\n[link]\nkind = "samples"\ncsv = "m.csv"\n')
    with pytest.raises(ConfigError, match=r"'m.csv' row 4, column 'delay_ms': '-0.4' is "):
        load_profile(p)


def test_a_profile_path_may_not_leave_the_scenario_folder(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    _write(tmp_path, HARQ, "cells.toml")
    sc = _write(tmp_path / "sub", '[network]\nlatency_profile = "../cells.toml"\n')
    with pytest.raises(ConfigError, match="network.latency_profile: '../cells.toml' leaves"):
        load_scenario(sc)


def test_a_sweep_over_profiles_resolves_each_file(tmp_path: Path) -> None:
    _write(tmp_path, HARQ, "a.toml")
    _write(tmp_path, HIST, "b.toml")
    sc = load_scenario(_write(tmp_path, '[network]\nn_servers = 2\n[sweep.axes]\n'
                                        '"network.latency_profile" = ["a.toml", "b.toml"]\n'))
    got = [network_setting(c.network).uplink for _, c in sc.cells()]
    assert isinstance(got[0], HarqProfile) and isinstance(got[1], HistogramDelay)
    from emcsim.experiments.paired import cell_label

    assert cell_label(sc.cells()[1][0]) == "profile b.toml"


def test_parse_profile_names_the_file_and_key() -> None:
    with pytest.raises(ConfigError, match=r"^mine\.toml: uplink\.kind: 'gauss' is not "
                                          r"allowed; allowed: one of 'ideal', 'harq'"):
        parse_profile({"delay_unit": "ms", "uplink": {"kind": "gauss"},
                       "downlink": {"kind": "ideal"}}, "mine.toml")
