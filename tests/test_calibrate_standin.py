"""The stand-in calibration: inverting the stand-in's curve, and a small end-to-end run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis import calibrate_standin as cal
from emcsim.experiments.stats import Interval


def _iv(est: float, half: float) -> Interval:
    return Interval(est, est - half, est + half, 10, 0.95)


LAM = np.array([0.0, 100.0, 200.0, 300.0, 400.0])
MEAN = np.array([30.0, 25.0, 18.0, 10.0, 2.0])


def test_equivalent_lambda_inverts_the_curve_exactly() -> None:
    band = np.full(5, 1.0)
    got = cal.equivalent_lambda(LAM, MEAN, MEAN - band, MEAN + band, _iv(21.5, 0.5))
    assert got["estimate"] == pytest.approx(150.0)  # halfway between 25 and 18
    # band [m - 1, m + 1] meets [21, 22] from m = 23 (lambda 128.6) to m = 20 (171.4)
    assert got["low"] == pytest.approx(100 + 2 / 7 * 100)
    assert got["high"] == pytest.approx(100 + 5 / 7 * 100)
    assert got["low"] <= got["estimate"] <= got["high"] and got["censored"] is None


def test_equivalent_lambda_is_censored_at_the_ends_and_ignores_noise_upwards() -> None:
    zero = np.zeros(5)
    top = cal.equivalent_lambda(LAM, MEAN, MEAN, MEAN, _iv(31.0, 0.1))
    assert top["estimate"] == 0.0 and top["censored"] == "below"
    bottom = cal.equivalent_lambda(LAM, MEAN, MEAN, MEAN, _iv(1.0, 0.1))
    assert math.isinf(bottom["estimate"]) and bottom["censored"] == "above"
    assert math.isinf(bottom["high"])
    bumpy = np.array([30.0, 25.0, 26.0, 10.0, 2.0])  # noise: the curve cannot rise
    got = cal.equivalent_lambda(LAM, bumpy, bumpy + zero, bumpy, _iv(25.0, 0.0))
    assert got["estimate"] == pytest.approx(100.0)


SMALL = """
name = "small-flows"
seed = 0
[world]
map_id = 160
[mpc]
max_ticks = 700
[network]
request_model = "mm1"
late_requests = "drop"
load_mu = 500.0
n_servers = 4
capacities = [5, 10, 20, 40]
latency = 1
[traffic]
od = "shared"
flow_per_min = 30.0
duration_s = 2.0
[sweep]
replications = 2
[sweep.axes]
"traffic.flow_per_min" = [30, 120]
"""


def test_small_calibration_end_to_end(tmp_path, capsys) -> None:
    sc = tmp_path / "small.toml"
    sc.write_text(SMALL)
    out = tmp_path / "c.png"
    args = [str(sc), "--lambdas", "0,250", "--store", str(tmp_path / "c.db"), "--json",
            "--workers", "0"]
    assert cal.main([*args, "-o", str(out)]) == 0
    text = capsys.readouterr().out
    res = json.loads(text)
    assert res["axis"] == "traffic.flow_per_min"
    assert [r["value"] for r in res["explicit"]] == [30.0, 120.0]
    one, four = res["explicit"]
    assert one["cars"]["estimate"] == 1.0 and four["cars"]["estimate"] == 4.0
    zero = res["standin"][0]
    # a flow of one car and the stand-in at lambda = 0 are the same episodes (same seeds)
    assert one["samples_per_tick"] == zero["samples_per_tick"]
    assert one["lambda_equivalent"]["estimate"] == 0.0
    # four cars on the road at once at most, one at least; every car counts
    assert 1.0 <= four["on_road"]["estimate"] <= 4.0
    assert four["car0_samples_per_tick"]["estimate"] >= four["samples_per_tick"]["low"] - 50
    assert set(four["represents"]) == {"ok", "why", "standin_ratio"}
    assert 0.0 < four["cost_ratio"]["estimate"] < 2.0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # resumable: a second run reuses the store (same answer)
    assert cal.main(args) == 0
    assert capsys.readouterr().out == text
    assert "every car counts" in cal.table(res)
    # more stand-in seeds: the fleet's two seeds stay paired, the curve uses all four
    more = [*args, "--standin-replications", "4"]
    assert cal.main(more) == 0
    res4 = json.loads(capsys.readouterr().out)
    assert res4["standin_replications"] == 4 and res4["explicit"][0]["cars"] == one["cars"]
    assert len(res4["explicit"][1]["lambda_paired"]["per_seed"]) == 2
    assert res4["standin"][0]["cars"]["estimate"] == 1.0
    assert res4["standin"][0]["samples_per_tick"] != zero["samples_per_tick"]


def test_bad_arguments_exit_2(capsys) -> None:
    assert cal.main(["--lambdas", "5"]) == 2
    assert "--lambdas" in capsys.readouterr().err
    assert cal.main(["--replications", "1"]) == 2
    assert "--replications" in capsys.readouterr().err
    assert cal.main(["--replications", "3", "--standin-replications", "2"]) == 2
    assert "--standin-replications: 2 is not allowed" in capsys.readouterr().err


def test_the_paired_rate_interval_stays_on_the_grid() -> None:
    lam = np.array([0.0, 100.0, 200.0])
    curves = np.array([[10.0, 5.0, 0.0]] * 3)
    # targets at or above the curve (rate 0) on two seeds, 7.0 (rate 60) on the third
    res = cal.paired_lambda(lam, curves, np.array([10.0, 12.0, 7.0]))
    assert res["per_seed"] == [0.0, 0.0, 60.0]
    assert res["estimate"] == 20.0
    assert res["low"] == 0.0  # the t-interval would reach below 0
    assert 20.0 < res["high"] <= 200.0
