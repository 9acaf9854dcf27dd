"""What several test files share: the one-line refusal check, a small district file, the
checks that no worker process is left (in this process, or among given process ids), and a
tiny sweep with its stored records.

Not a test module (pytest collects ``test_*.py`` only); the test files import it by name,
as pytest puts this folder on ``sys.path`` for the test modules in it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import multiprocessing
import time
from pathlib import Path


def check_one_line_exit_2(rc: int, err: str, names: tuple[str, ...], argv: list[str]) -> None:
    """A refusal: exit 2, one stderr line that starts with ``emcsim`` and names every one
    of ``names``, no traceback."""
    assert rc == 2, (argv, err)
    assert "Traceback" not in err, err
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, (argv, err)
    assert lines[0].startswith("emcsim"), lines[0]
    for name in names:
        assert name in lines[0], (name, lines[0])


def box(x0: float, y0: float, x1: float, y1: float) -> list:
    """A rectangle as GeoJSON polygon coordinates (one closed ring)."""
    return [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]


def small_district(**site) -> dict:
    """A 40 m x 40 m district: one building, a start, a goal and one site named ``a`` (its
    extra properties ``site``)."""
    return {"type": "FeatureCollection", "emcsim": {"unit": "m", "extent": [0, 0, 40, 40]},
            "features": [
                {"type": "Feature", "properties": {"role": "obstacle"},
                 "geometry": {"type": "Polygon", "coordinates": box(15, 15, 25, 25)}},
                {"type": "Feature", "properties": {"role": "start"},
                 "geometry": {"type": "Point", "coordinates": [5, 5]}},
                {"type": "Feature", "properties": {"role": "goal"},
                 "geometry": {"type": "Point", "coordinates": [35, 35]}},
                {"type": "Feature", "properties": {"role": "site", "name": "a", **site},
                 "geometry": {"type": "Point", "coordinates": [5, 35]}}]}


#: A Dask worker preload that makes ``emcsim`` unimportable in the worker (a worker of an
#: environment without it).
NO_EMCSIM_PRELOAD = """\
import sys

class _Hide:
    def find_spec(self, name, path=None, target=None):
        if name == "emcsim" or name.startswith("emcsim."):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return None

sys.meta_path.insert(0, _Hide())
"""


def no_worker_left() -> None:
    """Within 10 s this process has no child process left (a pool's workers are gone)."""
    deadline = time.monotonic() + 10
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert multiprocessing.active_children() == []


def tiny_sweep():
    """40 ticks, 2 cells x 3 replications x 2 controllers (12 episodes)."""
    from emcsim.config import Scenario, SweepConfig

    base = Scenario().with_overrides({"mpc.max_ticks": 40})
    sweep = SweepConfig(axes=(("network.n_servers", (0, 2)), ("network.latency", (1,))),
                        replications=3)
    return dataclasses.replace(base, name="tiny", sweep=sweep)


def stored_records(path: Path) -> dict[tuple, str]:
    """A store's records by (cell, replication, controller), as JSON text."""
    from emcsim.experiments.store import ResultStore

    with ResultStore(path, create=False) as store:
        return {(r["cell"], r["replication"], r["controller"]):
                json.dumps(r["record"], sort_keys=True) for r in store.records()}


def alive(pids: list[int]) -> list[int]:
    """Those of ``pids`` still running (a zombie, waiting to be reaped, is not): psutil's
    view, the test skipped without it."""
    import pytest

    psutil = pytest.importorskip("psutil")
    out = []
    for pid in pids:
        with contextlib.suppress(psutil.NoSuchProcess):
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                out.append(pid)
    return out
