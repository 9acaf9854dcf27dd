"""Where emcsim keeps its caches, and how their folders are created.

One root holds every cache: ``$EMCSIM_CACHE_DIR`` when set, else
``$XDG_CACHE_HOME/emcsim``, else ``~/.cache/emcsim``. Inside it, ``numba/<source hash>``
holds numba's compiled kernels (pickled index files that numba loads),
``histories/`` (or the folder that ``prior.cache_dir`` names) the observation histories,
``references/`` the reference paths of seeded maps and origin-destination pairs, and
``arrays/`` the primitive libraries' selections and the seeded maps' rasters (about 2 MB a
map at the default 512 cells a unit; :mod:`emcsim.world.reference_cache`, NumPy files read
without pickle). Every key includes emcsim's source hash, so an edited emcsim computes
afresh; nothing prunes the entries of older sources (delete the folder to reclaim them).
The environment chooses the root; a scenario file never does.

Folders are created owner-only (``0o700``), the root and every folder below it that emcsim
creates or uses, so another user can neither read nor plant a file that emcsim will load.
"""

from __future__ import annotations

import contextlib
import os
import stat
from pathlib import Path

__all__ = ["cache_root", "private_dir"]


def cache_root() -> Path:
    """The emcsim cache directory (read from the environment at every call)."""
    own = os.environ.get("EMCSIM_CACHE_DIR")
    if own:
        return Path(own).expanduser().absolute()
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache").absolute() / "emcsim"


def _own(d: Path) -> None:
    """Make an existing folder owner-only; refuse one that belongs to another user."""
    st = d.stat()
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise PermissionError(f"{d}: the cache folder belongs to user {st.st_uid}, not to "
                              "this user; emcsim keeps caches only in folders of its own")
    if stat.S_IMODE(st.st_mode) != 0o700:
        d.chmod(0o700)


def private_dir(path: str | os.PathLike[str], root: str | os.PathLike[str] | None = None
                ) -> Path:
    """Create ``path`` (owner-only) and return it.

    With ``root`` (``path`` inside it), ``root`` and every folder from it down to ``path``
    are created ``0o700`` where missing and tightened to ``0o700`` where they exist (they
    must belong to this user). Without, only missing folders are created ``0o700``; folders
    that exist are left as they are (a folder the caller chose).

    Raises
    ------
    ValueError
        ``path`` is not inside ``root``.
    PermissionError, OSError
        A folder cannot be created, or belongs to another user.
    """
    p = Path(path).absolute()
    if root is None:
        missing = [d for d in (p, *p.parents) if not d.exists()]
        for d in reversed(missing):
            with contextlib.suppress(FileExistsError):  # made by another process
                d.mkdir(mode=0o700)
        return p
    r = Path(root).absolute()
    rel = p.relative_to(r)  # ValueError when p escapes r
    if ".." in rel.parts:
        raise ValueError(f"{p}: not inside the cache directory {r}")
    for d in reversed([x for x in r.parents if not x.exists()]):
        with contextlib.suppress(FileExistsError):  # made by another process
            d.mkdir(mode=0o700)
    d = r
    for part in ("", *rel.parts):
        d = d / part if part else d
        if not d.exists():
            with contextlib.suppress(FileExistsError):  # made by another process
                d.mkdir(mode=0o700)
        _own(d)
    return p
