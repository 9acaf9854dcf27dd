"""The numba cache folder follows the package source."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numba
import pytest

import emcsim
import emcsim._jit  # noqa: F401 - configures the cache
from emcsim import _numba_cache


def test_source_hash_is_stable_and_selects_the_cache_folder(monkeypatch) -> None:
    h = _numba_cache.source_hash()
    assert h == _numba_cache.source_hash()
    assert len(h) == 16
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("EMCSIM_CACHE_DIR", raising=False)  # a user's own root wins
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


_KERNEL_CACHE_PATHS = """
import importlib, json, pkgutil, sys
import emcsim
from numba.core.dispatcher import Dispatcher
# fork_preload decorates no kernel: importing it is the fork server's warm-up, two episodes
# that would compile every kernel into the empty cache (about 40 CPU seconds)
for m in pkgutil.walk_packages(emcsim.__path__, "emcsim."):
    if not m.name.startswith(("emcsim.plots", "emcsim.bench", "emcsim.__main__",
                              "emcsim.experiments.fork_preload")):
        importlib.import_module(m.name)
import numba
paths = {f"{name}.{k}": v._cache.cache_path for name, mod in list(sys.modules.items())
         if name.startswith("emcsim") for k, v in vars(mod).items()
         if isinstance(v, Dispatcher) and v._cache.cache_path is not None
         and v.py_func.__module__ == name}
print(json.dumps({"folder": numba.config.CACHE_DIR, "paths": paths}))
"""


def test_every_cached_kernel_uses_the_source_hashed_folder(tmp_path) -> None:
    """Each kernel's cache folder is chosen when it is decorated: a kernel module that
    imported numba before :mod:`emcsim._jit` configured it would cache next to its source,
    where an edit to a kernel it calls would not invalidate it."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["EMCSIM_CACHE_DIR"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", _KERNEL_CACHE_PATHS], env=env, check=True,
                         capture_output=True, text=True).stdout
    got = json.loads(out.strip().splitlines()[-1])
    folder = f"{tmp_path}/numba/{_numba_cache.source_hash()}"
    assert got["folder"] == folder
    assert len(got["paths"]) > 20  # the engine's, the world's, the network's kernels
    wrong = {k: p for k, p in got["paths"].items() if not p.startswith(folder)}
    assert not wrong


def test_kernel_modules_take_numba_from_emcsim_jit() -> None:
    """The source side of the test above: every module that decorates a cached kernel
    imports ``nb`` from :mod:`emcsim._jit` (no module imports numba on its own first)."""
    root = Path(emcsim.__file__).parent
    takes_nb = re.compile(r"^from emcsim\._jit import (.*, )?nb(,|$)", re.MULTILINE)
    offenders = [str(p.relative_to(root)) for p in root.rglob("*.py")
                 if "cache=True" in p.read_text() and p.name != "_jit.py"
                 and not takes_nb.search(p.read_text())]
    assert not offenders


_LIGHT = """
import sys
import {module}
print(" ".join(m for m in ("numba", "scipy.stats", "pandas", "matplotlib")
               if m in sys.modules))
"""


@pytest.mark.parametrize("module", ["emcsim", "emcsim.config",
                                    "emcsim.experiments.sweep"])
def test_the_driver_side_loads_no_kernels(module) -> None:
    """A sweep's driver, the configuration and ``import emcsim`` load neither numba nor
    scipy.stats (issue 12's memory: 90 and 45 MB a process); the workers load the kernels.
    """
    out = subprocess.run([sys.executable, "-c", _LIGHT.format(module=module)], check=True,
                         capture_output=True, text=True).stdout
    assert out.strip() == ""


def test_public_names_resolve_lazily() -> None:
    for name in emcsim.__all__:
        assert getattr(emcsim, name) is not None
    assert set(emcsim.__all__) <= set(dir(emcsim))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        emcsim.nope  # noqa: B018
