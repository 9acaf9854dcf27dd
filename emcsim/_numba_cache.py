"""Keep numba's on-disk cache consistent with the whole package source.

numba invalidates a cached function when *its own* file changes, not when a kernel it calls
(in another file) changes: after an edit to ``vehicle.py`` a cached ``mpc.py`` kernel would
still run the old step. emcsim therefore keeps its cache in a folder named by a hash of
every module of the package, so any change of the source selects a fresh cache. An explicit
``NUMBA_CACHE_DIR`` is respected as given.

The folder holds pickled index files that numba loads, so it is created owner-only
(``0o700``, as is the emcsim cache directory around it, :mod:`emcsim.caches`); a folder that
belongs to another user is not used (numba then caches in a fresh private temporary folder).
:mod:`emcsim._jit` configures it once a process, before the first kernel is defined.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from pathlib import Path

from emcsim.caches import cache_root, private_dir

__all__ = ["cache_folder", "configure_cache", "kernels_cached", "source_hash"]


#: The modules whose code decides simulation results (kernels and the models around them);
#: experiments, plots and the CLI do not.
MODEL_PARTS = ("config.py", "validation.py", "rng.py", "control", "world", "network", "sim")


def source_hash() -> str:
    """SHA-256 (16 hex digits) of the paths and contents of the model's modules."""
    root = Path(__file__).parent
    h = hashlib.sha256()
    files = [p for part in MODEL_PARTS
             for p in ([root / part] if part.endswith(".py") else (root / part).rglob("*.py"))]
    for p in sorted(files):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_folder() -> Path:
    """Where numba keeps this emcsim's compiled kernels (``NUMBA_CACHE_DIR`` when set)."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    return Path(given) if given else cache_root() / "numba" / source_hash()


def kernels_cached() -> bool:
    """Whether compiled kernels of this emcsim are on disk (numba's index files, ``*.nbi``,
    in :func:`cache_folder`): the first episode then loads them (about a second) instead of
    compiling them (tens of seconds)."""
    try:
        return any(cache_folder().rglob("*.nbi"))
    except OSError:
        return False


def configure_cache() -> str | None:
    """Point numba's cache at ``<emcsim cache directory>/numba/<source hash>``, owner-only.

    The cache directory is ``$EMCSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/emcsim``, else
    ``~/.cache/emcsim``. Returns the folder, or ``None`` when ``NUMBA_CACHE_DIR`` is set by
    the user.
    """
    import numba  # here: the driver reads source_hash() without loading numba

    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    root = cache_root()
    folder = root / "numba" / source_hash()
    try:
        private_dir(folder, root)
    except (OSError, ValueError) as exc:
        folder = Path(tempfile.mkdtemp(prefix="emcsim-numba-"))  # mkdtemp: owner-only
        warnings.warn(f"emcsim: cannot use {root} for numba's cache ({exc}); caching in "
                      f"{folder} for this process", RuntimeWarning, stacklevel=2)
    numba.config.CACHE_DIR = str(folder)
    return str(folder)
