"""Reference paths of origin-destination pairs, kept on disk (issue 19).

A car of ``traffic.od = "random"`` drives its own pair with its own RRT* reference (about
0.5 s to plan on map 160). The same seed gives the same pairs in every cell of a sweep or a
plan (the server count, the load, the controller do not change them), and the cells run in
different worker processes, so the in-process cache alone would plan each pair once per
worker and cell. This cache plans it once per machine: one small ``.npz`` per pair under
``<cache root>/references`` (:func:`emcsim.caches.cache_root`, owner-only folders), keyed by
the world's own configuration (map, planner, vehicle), the generator version, the pair, and
the hash of emcsim's model code (:func:`emcsim._numba_cache.source_hash`: an edited planner
plans again). A pair without a path is kept too (``.json`` with the reason), so it is not
planned again either. A file that cannot be read is planned again and replaced; the cache
never changes a result (a cached reference is the one the planner gives, bit for bit).

A seeded map's own reference is kept the same way, and so is the library's farthest-point
selection (:func:`cached_array`, ``<cache root>/arrays``): each is about a sixth of a second
that every worker process and every ``emcsim`` command spent again (issue 24).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from emcsim.atomic import atomic_path
from emcsim.caches import cache_root, private_dir
from emcsim.world.reference import NoReferencePathError, ReferencePath

__all__ = ["cached_array", "cached_reference", "reference_dir"]


def reference_dir() -> Path:
    """The folder of the cached references (read from the environment at every call)."""
    return cache_root() / "references"


def _key(parts: tuple) -> str:
    from emcsim._numba_cache import source_hash

    return hashlib.sha256(repr((parts, source_hash())).encode()).hexdigest()[:32]


def cached_reference(parts: tuple, plan) -> ReferencePath:
    """``plan()`` (a :class:`ReferencePath`, or :class:`NoReferencePathError`), computed
    once for the identity ``parts`` (a tuple whose ``repr`` is the configuration: frozen
    config dataclasses, numbers, strings) and read from disk afterwards."""
    key = _key(parts)
    d = reference_dir() / key[:2]
    npz, bad = d / f"{key}.npz", d / f"{key}.json"
    got = _read(npz, bad)
    if got is not None:
        if isinstance(got, NoReferencePathError):
            raise got
        return got
    try:
        ref = plan()
    except NoReferencePathError as exc:
        _write_failure(d, bad, exc)
        raise
    _write(d, npz, ref)
    return ref


def _read(npz: Path, bad: Path) -> ReferencePath | NoReferencePathError | None:
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
        if npz.exists():
            with np.load(npz, allow_pickle=False) as f:
                return ReferencePath(waypoints=f["waypoints"], points=f["points"],
                                     cumlen=f["cumlen"], length=float(f["length"]))
        if bad.exists():
            doc = json.loads(bad.read_text())
            values = {k: tuple(v) if isinstance(v, list) else v
                      for k, v in doc["values"].items()}
            return NoReferencePathError(doc["kind"], values)
    return None


def _write(d: Path, npz: Path, ref: ReferencePath) -> None:
    with contextlib.suppress(OSError, ValueError):  # a cache that cannot be written: plan
        private_dir(d, cache_root())                # again next time
        with atomic_path(npz, suffix=".npz") as tmp:
            np.savez(tmp, waypoints=ref.waypoints, points=ref.points, cumlen=ref.cumlen,
                     length=np.float64(ref.length))
        os.chmod(npz, 0o600)


def _write_failure(d: Path, bad: Path, exc: NoReferencePathError) -> None:
    with contextlib.suppress(OSError, ValueError, TypeError):
        private_dir(d, cache_root())
        text = json.dumps({"kind": exc.kind, "values": exc.values})
        with atomic_path(bad) as tmp:
            tmp.write_text(text)
        os.chmod(bad, 0o600)


def cached_array(parts: tuple, compute) -> np.ndarray:
    """``compute()`` (an ndarray of numbers), computed once for the identity ``parts`` (as
    :func:`cached_reference`) and read from ``<cache root>/arrays`` afterwards, bit for
    bit."""
    key = _key(("array", parts))
    d = cache_root() / "arrays" / key[:2]
    npy = d / f"{key}.npy"
    with contextlib.suppress(OSError, ValueError):
        if npy.exists():
            return np.load(npy, allow_pickle=False)
    out = np.asarray(compute())
    with contextlib.suppress(OSError, ValueError):  # a cache that cannot be written:
        private_dir(d, cache_root())                # compute again next time
        with atomic_path(npy, suffix=".npy") as tmp:
            np.save(tmp, out, allow_pickle=False)
        os.chmod(npy, 0o600)
    return out
