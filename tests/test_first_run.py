"""The first run is honest (issue 22): the first episode says that the kernels compile, the
ETA counts from the end of the first episode, and ``emcsim warmup`` compiles them ahead."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from emcsim import _numba_cache
from emcsim.cli import main
from emcsim.progress import COMPILE_NOTE, Progress

ROOT = Path(__file__).resolve().parents[1]
STANDARD = str(ROOT / "scenarios" / "standard_mpc.toml")


class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_the_eta_starts_after_the_first_unit(monkeypatch) -> None:
    """A first episode of 60 s (compiling), then one a second: the ETA is the remaining
    episodes at one a second, not at 60; the elapsed time is the whole."""
    clock = _Clock()
    monkeypatch.setattr("tqdm.std.time", clock)
    log = io.StringIO()
    bar = Progress("run x", total=11, stream=log, interval_s=1.0, first_note=COMPILE_NOTE)
    assert log.getvalue() == f"run x: {COMPILE_NOTE}\n"  # said at once
    clock.t += 60.0
    bar.update()
    for _ in range(2):
        clock.t += 1.0
        bar.update()
    fd = bar._bar.format_dict
    remaining = (fd["total"] - fd["n"]) / fd["rate"]
    assert fd["n"] == 3 and fd["elapsed"] == pytest.approx(62.0)
    assert remaining == pytest.approx(8.0, rel=0.05)  # (11 - 3) episodes at 1 s each
    assert COMPILE_NOTE not in bar._bar.desc
    bar.finish()
    lines = log.getvalue().splitlines()
    assert lines[1].startswith("run x: 1/11 ep") and "<?" in lines[1]  # no ETA from one
    assert "<00:08" in lines[-2] or "<00:0" in lines[-2], lines


def test_without_the_fix_the_eta_would_be_minutes(monkeypatch) -> None:
    """The check above can fail: a plain tqdm bar gives 165 s for the same clock."""
    from tqdm import tqdm

    clock = _Clock()
    monkeypatch.setattr("tqdm.std.time", clock)
    b = tqdm(total=11, file=io.StringIO(), mininterval=1.0, smoothing=0)
    clock.t += 60.0
    b.update()
    for _ in range(2):
        clock.t += 1.0
        b.update()
    fd = b.format_dict
    rate = fd["rate"] or (fd["n"] - fd["initial"]) / fd["elapsed"]
    assert (fd["total"] - fd["n"]) / rate > 100
    b.close()


def test_kernels_cached_reads_the_cache_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert _numba_cache.cache_folder() == tmp_path
    assert not _numba_cache.kernels_cached()
    (tmp_path / "emcsim" / "control").mkdir(parents=True)
    (tmp_path / "emcsim" / "control" / "mpc.run_mpc_episode-1.py311.nbi").write_bytes(b"")
    assert _numba_cache.kernels_cached()


def test_the_first_episode_says_it_compiles(monkeypatch, capsys) -> None:
    monkeypatch.setattr(_numba_cache, "kernels_cached", lambda: False)
    argv = ["run", STANDARD, "--set", "mpc.max_ticks=10", "--episodes", "2"]
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].endswith(f": {COMPILE_NOTE}"), err
    assert main([*argv, "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(_numba_cache, "kernels_cached", lambda: True)
    assert main(argv) == 0
    assert COMPILE_NOTE not in capsys.readouterr().err


def test_warmup_runs_every_path_and_leaves_the_kernels_cached(capsys) -> None:
    from emcsim.warmup import WARMUP_PATHS

    assert main(["warmup", "--json", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [s["what"] for s in doc["steps"]] == [w for w, _, _ in WARMUP_PATHS]
    assert all(s["seconds"] >= 0 for s in doc["steps"])
    assert _numba_cache.kernels_cached() and doc["cache"] == str(_numba_cache.cache_folder())
    assert main(["warmup", "--seed", "1"]) == 2
