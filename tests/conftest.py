"""Fixtures every test gets."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

#: Set by pytest itself at each phase of a test: not restored here.
_PYTEST_VARIABLE = "PYTEST_CURRENT_TEST"


@pytest.fixture(autouse=True)
def _environment_restored() -> Iterator[None]:
    """No test leaves ``os.environ`` changed for the tests after it on its worker.

    ``monkeypatch.setenv`` undoes itself, but a library may not: Dask's nanny sets its
    pre-spawn variables (``OMP_NUM_THREADS``, ``MALLOC_TRIM_THRESHOLD_``,
    ``__DASK_PARENT_PID``, ...) in the process that starts a ``LocalCluster`` and leaves
    them. A changed environment is one the fork server was not started under, so every
    later pool on that worker spawned its workers instead of forking them
    (:mod:`emcsim.experiments.fork_server`).
    """
    before = {k: v for k, v in os.environ.items() if k != _PYTEST_VARIABLE}
    yield
    now = {k: v for k, v in os.environ.items() if k != _PYTEST_VARIABLE}
    if now != before:
        for k in set(now) - set(before):
            del os.environ[k]
        os.environ.update(before)
