"""The numba cache folder follows the package source."""

from __future__ import annotations

import numba

import emcsim  # noqa: F401 - configures the cache
from emcsim import _numba_cache


def test_source_hash_is_stable_and_selects_the_cache_folder(monkeypatch) -> None:
    h = _numba_cache.source_hash()
    assert h == _numba_cache.source_hash()
    assert len(h) == 16
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "/tmp/emcsim-test-cache")
    old = numba.config.CACHE_DIR
    try:
        folder = _numba_cache.configure_cache()
        assert folder == f"/tmp/emcsim-test-cache/emcsim/numba/{h}"
        assert numba.config.CACHE_DIR == folder
    finally:
        numba.config.CACHE_DIR = old


def test_explicit_numba_cache_dir_is_respected(monkeypatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere")
    assert _numba_cache.configure_cache() is None
