"""Sampling priors from localized observation histories (paper II-B3, IV-D).

Anchors (IV-D1, IV-D2)
    ``f_mapping(s) = A``: the heading is dropped and x, y are rounded to
    ``decimals`` places (evaluation IV-E: 2; IV-D2 mentions 3). Rounding is
    *half-up on the scaled binary value*: ``i = floor(x 10^d + 0.5)``, so
    ``0.125 -> 13`` at ``d = 2`` (NumPy's banker's ``np.round`` gives 12).
    The pair is packed exactly into one int64,
    ``key = i_x 2^32 + (i_y + 2^31)``, collision-free for ``|i_x|, |i_y| < 2^30``
    (``|x| < 1.07e6`` at ``d = 3``); :func:`anchor_xy` decodes it. Keys sort
    x-major. :func:`anchor_key` (numba, scalar) returns :data:`NO_ANCHOR` for a
    position outside that range or not finite; :func:`anchor_keys` (NumPy) raises.

Collection (IV-D2)
    ``D'_prior = {(A, h)}``: of the first ``omega`` *runs* of the input order
    (Omega counts runs, valid or not: the paper's largest Omega, 3600, is its
    total run count), the valid ones (reached, no collision) are sorted by
    cost-to-go (stable, ties keep input order) and ``floor(trim n + 1e-9)`` are
    dropped at each end. So Omega is applied *before* trimming: a library of
    Omega runs is the IV-D2 pipeline applied to the data the system had after
    Omega runs (trimming against later runs would use data not yet collected).
    Every tick ``t`` of a kept run adds the executed primitive ``chosen[t]`` at
    the anchor of the pose it was chosen at, ``poses[t]``. Valid runs must carry
    a trace, and all used runs one map; otherwise ValueError.

Sampling (IV-D3, IV-D4)
    ``P_E(j | A) = count_j / |h_A|`` and ``P_optimal = (1 - beta) P_U + beta P_E``
    at anchors with data, ``P_U`` elsewhere. One uniform ``u`` per sample is mapped
    by composition: with data and ``u < beta`` the index is ``P_E``'s inverse CDF at
    ``u / beta`` (binary search in the anchor's cumulative array); otherwise it is
    ``floor(K (u - b) / (1 - b))`` with ``b = beta`` at anchors with data, ``b = 0``
    elsewhere. ``b = 0`` gives ``floor(u K)`` bit for bit (``u - 0 = u``,
    ``u / 1 = u``), so ``beta = 0`` reproduces the uniform sampler and keeps common
    random numbers; ``beta = 1`` never takes the uniform branch (no division by 0).

Online Laplace rule (II-B3)
    ``p_j = (1 + sum_{a in h_i} 1[a = j]) / (K + |h_i|)`` per anchor, ``h_i`` the
    indices observed there. :class:`LaplacePrior` keeps the integer cumulative
    weights ``W_j = j + 1 + sum_{k <= j} count_k`` (an O(K) update, about 1 us for
    K = 1000) and returns the first ``j`` with ``W_j > u (K + |h_i|)``; with no
    history ``W_j = j + 1`` and that is exactly ``floor(u K)``.

Appendix
    With ``N`` samples the best beats the mean ``mu`` with probability
    ``delta = 1 - (1 - P_mu-)^N``, ``P_mu-`` the probability that one sample costs
    at most ``mu``: ``|D_-| / K`` uniformly, ``m_- / m`` under ``P_E``
    (``beta = 1``); ``delta_2 >= delta_1`` iff ``m_- / m >= |D_-| / K``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emcsim._jit import nb
from emcsim.atomic import atomic_path
from emcsim.control.fastcall import entry_point

if TYPE_CHECKING:
    from emcsim.sim.result import EpisodeResult

__all__ = ["NO_ANCHOR", "LaplacePrior", "PriorHistory", "PriorSampler", "anchor_key",
           "anchor_keys", "anchor_xy", "cached_history", "collect_history", "history_hash",
           "prior_indices"]

#: Key of "no anchor" (a position out of range or not finite); no stored key equals it.
NO_ANCHOR = np.iinfo(np.int64).min
_SCALES = np.array([10.0 ** d for d in range(7)])  # exact powers of ten, decimals 0..6
_LIM = float(2 ** 30)
_SHIFT = 2 ** 32
_BIAS = 2 ** 31
_FORMAT = 1


def _check_decimals(decimals: int) -> None:
    if not 0 <= int(decimals) <= 6:
        raise ValueError(f"decimals: {decimals} is outside 0..6")


@nb.njit(cache=True)
def anchor_key(x: float, y: float, decimals: int) -> int:
    """The anchor key of a position (numba; :data:`NO_ANCHOR` when out of range)."""
    s = _SCALES[decimals]
    vx = np.floor(x * s + 0.5)
    vy = np.floor(y * s + 0.5)
    if not (abs(vx) < _LIM and abs(vy) < _LIM):  # also false for NaN
        return NO_ANCHOR
    return np.int64(vx) * _SHIFT + (np.int64(vy) + _BIAS)


def anchor_keys(x: np.ndarray, y: np.ndarray, decimals: int) -> np.ndarray:
    """Vectorised :func:`anchor_key` (int64, the broadcast shape of ``x, y``).

    Raises ValueError for a position out of range or not finite; ``decimals`` is 0..6.
    """
    _check_decimals(decimals)
    s = _SCALES[decimals]
    vx = np.floor(np.asarray(x, dtype=np.float64) * s + 0.5)
    vy = np.floor(np.asarray(y, dtype=np.float64) * s + 0.5)
    if not (np.all(np.abs(vx) < _LIM) and np.all(np.abs(vy) < _LIM)):
        raise ValueError(f"anchor_keys: a position is not finite or beyond |v| < 2^30 / "
                         f"10^{decimals}")
    return vx.astype(np.int64) * _SHIFT + (vy.astype(np.int64) + _BIAS)


def anchor_xy(keys: np.ndarray, decimals: int) -> tuple[np.ndarray, np.ndarray]:
    """Decode anchor keys to their rounded positions ``(i_x, i_y) / 10^d``."""
    k = np.asarray(keys, dtype=np.int64)
    iy = k % _SHIFT - _BIAS
    ix = (k - iy - _BIAS) // _SHIFT
    return ix / _SCALES[decimals], iy / _SCALES[decimals]


def history_hash(scenario_hashes: Sequence[str], map_id: int) -> str:
    """Identity of a pool of source runs: SHA-256 of its sorted scenario hashes and map."""
    text = "|".join(sorted(set(scenario_hashes))) + f"#map={int(map_id)}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class PriorHistory:
    """``D'_prior`` in CSR layout: anchor ``a`` owns ``idx/counts[offsets[a]:offsets[a+1]]``.

    Attributes
    ----------
    keys : ndarray, shape (n_anchors,), int64
        Sorted anchor keys.
    offsets : ndarray, shape (n_anchors + 1,), int64
    idx : ndarray, shape (nnz,), int64
        Primitive indices, increasing within an anchor.
    counts : ndarray, shape (nnz,), int64
        Occurrences, all positive.
    K, decimals : int
    scenario_hash : str
        Identity of the source runs (:func:`history_hash` unless given).
    omega : int or None
        Runs the history was collected from (None: all given).
    info : dict
        trim, map_id, generator_version, runs, valid, used, dropped_low/high.
    """

    keys: np.ndarray
    offsets: np.ndarray
    idx: np.ndarray
    counts: np.ndarray
    K: int  # noqa: N815 - the paper's symbol
    decimals: int
    scenario_hash: str
    omega: int | None = None
    info: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        _check_decimals(self.decimals)
        o = self.offsets
        if o.shape != (self.keys.size + 1,) or o[0] != 0 or o[-1] != self.idx.size \
                or self.counts.shape != self.idx.shape or np.any(np.diff(o) <= 0):
            raise ValueError("PriorHistory: inconsistent CSR arrays")

    @property
    def n_anchors(self) -> int:
        """Number of anchors with data."""
        return int(self.keys.shape[0])

    @property
    def total(self) -> int:
        """Number of recorded (anchor, primitive) observations."""
        return int(self.counts.sum())

    def anchor_counts(self, x: float, y: float) -> np.ndarray:
        """Dense counts (K,) at the anchor of ``(x, y)`` (zeros without data)."""
        out = np.zeros(self.K, dtype=np.int64)
        a = _find(self.keys, anchor_key(x, y, self.decimals))
        if a >= 0:
            sl = slice(self.offsets[a], self.offsets[a + 1])
            out[self.idx[sl]] = self.counts[sl]
        return out

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write an ``.npz`` atomically (temporary file in the same folder + os.replace)."""
        path = Path(path)
        meta = {"format": _FORMAT, "K": self.K, "decimals": self.decimals,
                "scenario_hash": self.scenario_hash, "omega": self.omega, "info": self.info}
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, keys=self.keys, offsets=self.offsets, idx=self.idx,
                     counts=self.counts, meta=np.array(json.dumps(meta)))

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, K: int | None = None,  # noqa: N803
             scenario_hash: str | None = None, decimals: int | None = None) -> PriorHistory:
        """Read a history; a given K / scenario_hash / decimals that differs raises ValueError."""
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {n: z[n].astype(np.int64) for n in ("keys", "offsets", "idx", "counts")}
        if meta.get("format") != _FORMAT:
            raise ValueError(f"{path}: prior format {meta.get('format')} is not {_FORMAT}")
        for name, want in (("K", K), ("scenario_hash", scenario_hash), ("decimals", decimals)):
            if want is not None and meta[name] != want:
                raise ValueError(f"{path}: prior was built for {name}={meta[name]!r}, "
                                 f"not {want!r}; rebuild it")
        return cls(**arrays, K=int(meta["K"]), decimals=int(meta["decimals"]),
                   scenario_hash=meta["scenario_hash"], omega=meta["omega"], info=meta["info"])


def collect_history(results: Sequence[EpisodeResult], K: int, decimals: int,  # noqa: N803
                    trim: float = 0.10, omega: int | None = None,
                    scenario_hash: str | None = None) -> PriorHistory:
    """Build ``D'_prior`` from episode results (paper IV-D2; rules in the module doc).

    Parameters
    ----------
    results : sequence of EpisodeResult
        Runs in collection order; valid ones must carry a trace.
    K : int
        Library size; every chosen index must be in ``[0, K)``.
    decimals : int
        Anchor precision.
    trim : float
        Fraction dropped at each end of the cost-to-go order, in ``[0, 0.5)``.
    omega : int or None
        Use the first ``omega`` runs (None: all); more than given raises.
    scenario_hash : str or None
        Identity stored with the history; default :func:`history_hash` of the runs used.
    """
    _check_decimals(decimals)
    if not 0.0 <= trim < 0.5:
        raise ValueError(f"trim: {trim} is outside [0, 0.5)")
    if omega is not None and not 0 <= omega <= len(results):
        raise ValueError(f"omega: {omega} runs requested, {len(results)} given")
    runs = list(results[:omega] if omega is not None else results)
    valid = [r for r in runs if r.valid]
    for r in valid:
        if r.trace is None:
            raise ValueError(f"valid run (map {r.map_id}, seed {r.seed}) has no trace; "
                             "run it with trace=True")
    cost = np.array([r.cost_to_go for r in valid], dtype=np.float64)
    if not np.all(np.isfinite(cost)):
        raise ValueError("a valid run has a non-finite cost_to_go")
    n_drop = int(math.floor(trim * len(valid) + 1e-9))
    order = np.argsort(cost, kind="stable")
    kept = sorted(order[n_drop:len(valid) - n_drop].tolist())  # back to input order
    used = [valid[i] for i in kept]
    maps = {(r.map_id, r.generator_version) for r in used}
    if len(maps) > 1:
        raise ValueError(f"runs of several maps in one history: {sorted(maps)}")
    xs, ys, js = [np.empty(0)], [np.empty(0)], [np.empty(0, np.int64)]
    for r in used:
        tr = r.trace
        n = tr.chosen.shape[0]
        if tr.poses.shape != (n + 1, 3):
            raise ValueError(f"run seed {r.seed}: poses {tr.poses.shape} vs {n} ticks")
        xs.append(tr.poses[:n, 0])
        ys.append(tr.poses[:n, 1])
        js.append(np.asarray(tr.chosen, dtype=np.int64))
    j = np.concatenate(js)
    if j.size and (j.min() < 0 or j.max() >= K):
        raise ValueError(f"a chosen primitive index is outside [0, {K})")
    keys = anchor_keys(np.concatenate(xs), np.concatenate(ys), decimals)
    ukeys, offsets, idx, counts = _csr(keys, j, K)
    map_id, gen = next(iter(maps)) if maps else (-1, -1)
    if scenario_hash is None:
        scenario_hash = history_hash([r.scenario_hash for r in runs], map_id)
    info = {"trim": trim, "map_id": int(map_id), "generator_version": int(gen),
            "runs": len(runs), "valid": len(valid), "used": len(used),
            "dropped_low": n_drop, "dropped_high": n_drop}
    return PriorHistory(ukeys, offsets, idx, counts, int(K), int(decimals), scenario_hash,
                        omega, info)


def _csr(keys: np.ndarray, j: np.ndarray, K: int  # noqa: N803
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Count (key, index) pairs: sorted keys, offsets, indices, counts."""
    if keys.size == 0:
        e = np.empty(0, np.int64)
        return e, np.zeros(1, np.int64), e.copy(), e.copy()
    ukeys, inv = np.unique(keys, return_inverse=True)
    code, counts = np.unique(inv.ravel() * np.int64(K) + j, return_counts=True)
    anchor, idx = np.divmod(code, np.int64(K))
    offsets = np.searchsorted(anchor, np.arange(ukeys.size + 1)).astype(np.int64)
    return ukeys, offsets, idx.astype(np.int64), counts.astype(np.int64)


def cached_history(path: str | os.PathLike[str], build: Callable[[], PriorHistory],
                   K: int, scenario_hash: str) -> PriorHistory:  # noqa: N803
    """Load ``path`` if it exists (refusing a mismatch), else ``build()`` and save it."""
    if Path(path).exists():
        return PriorHistory.load(path, K=K, scenario_hash=scenario_hash)
    h = build()
    if h.K != K or h.scenario_hash != scenario_hash:
        raise ValueError(f"built prior has K={h.K}, hash {h.scenario_hash!r}; expected "
                         f"K={K}, hash {scenario_hash!r}")
    h.save(path)
    return h


@nb.njit(cache=True)
def _find(keys: np.ndarray, key: int) -> int:
    """Position of ``key`` in sorted ``keys``, or -1."""
    lo, hi = 0, keys.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < keys.shape[0] and keys[lo] == key:
        return lo
    return -1


@nb.njit(cache=True)
def prior_indices(u: np.ndarray, x: float, y: float, keys: np.ndarray, offsets: np.ndarray,
                  idx: np.ndarray, cum: np.ndarray, beta: float, decimals: int, K: int,  # noqa: N803
                  out: np.ndarray) -> np.ndarray:
    """Map uniforms to indices under ``P_optimal`` at the anchor of ``(x, y)`` (numba).

    ``u`` (n,) are uniforms in ``[0, 1)``; ``keys, offsets, idx, cum`` the
    :class:`PriorSampler` arrays (``cum``: ``P_E``'s CDF per anchor, last exactly 1);
    ``beta`` in ``[0, 1]``; ``out`` (n,) int64 is filled and returned.
    """
    a = _find(keys, anchor_key(x, y, decimals))
    b = beta if a >= 0 else 0.0
    lo = offsets[a] if a >= 0 else 0
    hi = offsets[a + 1] if a >= 0 else 0
    for i in range(u.shape[0]):
        ui = u[i]
        if a >= 0 and (ui < b or b >= 1.0):
            v = ui / b
            left, right = lo, hi
            while left < right:  # first cum > v
                mid = (left + right) // 2
                if cum[mid] > v:
                    right = mid
                else:
                    left = mid + 1
            out[i] = idx[min(left, hi - 1)]
        else:
            j = int(((ui - b) / (1.0 - b)) * K)
            out[i] = j if j < K else K - 1
    return out


class PriorSampler:
    """``P_optimal = (1 - beta) P_U + beta P_E`` over a :class:`PriorHistory` (IV-D3/D4).

    Attributes
    ----------
    keys, offsets, idx : ndarray
        The history's CSR arrays.
    cum : ndarray, shape (nnz,)
        ``P_E``'s cumulative probabilities per anchor, the last of each exactly 1.
    """

    def __init__(self, history: PriorHistory, beta: float) -> None:
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta: {beta} is outside [0, 1]")
        self.history = history
        self.beta = float(beta)
        self.K, self.decimals = history.K, history.decimals
        self.keys, self.offsets, self.idx = history.keys, history.offsets, history.idx
        sizes = np.diff(self.offsets)
        anchor = np.repeat(np.arange(sizes.size), sizes)
        cs = np.cumsum(history.counts)
        start = self.offsets[:-1]
        before = cs[start] - history.counts[start]  # counts of earlier anchors
        total = cs[self.offsets[1:] - 1] - before
        self.cum = (cs - before[anchor]) / total[anchor]  # integer ratios; last is 1.0
        self._into = None

    def has_data(self, x: float, y: float) -> bool:
        """Whether the anchor of ``(x, y)`` holds prior data."""
        return _find(self.keys, anchor_key(x, y, self.decimals)) >= 0

    def indices(self, u: np.ndarray, x: float, y: float) -> np.ndarray:
        """Primitive indices (int64, shape of ``u``) for uniforms ``u`` at ``(x, y)``."""
        uu = np.ascontiguousarray(u, dtype=np.float64).ravel()
        out = np.empty(uu.shape[0], dtype=np.int64)
        prior_indices(uu, float(x), float(y), self.keys, self.offsets, self.idx, self.cum,
                      self.beta, self.decimals, self.K, out)
        return out.reshape(np.shape(u))

    def indices_into(self, u: np.ndarray, x: float, y: float, out: np.ndarray) -> None:
        """:meth:`indices` of the 1-D uniforms ``u`` (float64) written into ``out`` (int64,
        contiguous), through the kernel's compiled entry point (resolved on first use: the
        replan loop calls it every tick with arguments of the same types)."""
        f = self._into
        if f is None:
            f = self._into = entry_point(prior_indices, u, float(x), float(y), self.keys,
                                         self.offsets, self.idx, self.cum, self.beta,
                                         self.decimals, self.K, out)
        f(u, x, y, self.keys, self.offsets, self.idx, self.cum, self.beta, self.decimals,
          self.K, out)

    def probabilities(self, x: float, y: float) -> np.ndarray:
        """Dense ``P_optimal`` (K,) at ``(x, y)``; ``1 / K`` everywhere without data."""
        c = self.history.anchor_counts(x, y)
        if c.sum() == 0:
            return np.full(self.K, 1.0 / self.K)
        return (1.0 - self.beta) / self.K + self.beta * c / c.sum()


class LaplacePrior:
    """The online rule of II-B3, ``p_j = (1 + count_j) / (K + |h_i|)``, for K primitives.

    Anchors as in :func:`anchor_key` with ``decimals``; one instance per edge node.
    """

    def __init__(self, K: int, decimals: int) -> None:  # noqa: N803
        _check_decimals(decimals)
        self.K, self.decimals = int(K), int(decimals)
        self._w: dict[int, np.ndarray] = {}  # anchor -> W_j = j + 1 + cumulative counts

    def _key(self, x: float, y: float) -> int:
        return int(anchor_key(float(x), float(y), self.decimals))

    def observe(self, x: float, y: float, j: int) -> None:
        """Add ``j`` to the history at the anchor of ``(x, y)`` (O(K); ignored at NO_ANCHOR)."""
        if not 0 <= j < self.K:
            raise ValueError(f"j: {j} is outside [0, {self.K})")
        key = self._key(x, y)
        if key == NO_ANCHOR:
            return
        w = self._w.get(key)
        if w is None:
            w = self._w[key] = np.arange(1, self.K + 1, dtype=np.int64)
        w[j:] += 1

    def history_size(self, x: float, y: float) -> int:
        """``|h_i|`` at the anchor of ``(x, y)``."""
        w = self._w.get(self._key(x, y))
        return 0 if w is None else int(w[-1] - self.K)

    def counts(self, x: float, y: float) -> np.ndarray:
        """Occurrences (K,) of each index in the anchor's history."""
        w = self._w.get(self._key(x, y))
        if w is None:
            return np.zeros(self.K, dtype=np.int64)
        return np.diff(w, prepend=0) - 1

    def probabilities(self, x: float, y: float) -> np.ndarray:
        """Dense ``p`` (K,) at the anchor of ``(x, y)``."""
        return (1 + self.counts(x, y)) / (self.K + self.history_size(x, y))

    def indices(self, u: np.ndarray, x: float, y: float) -> np.ndarray:
        """Inverse-CDF indices for uniforms ``u``; exactly ``floor(u K)`` without history."""
        u = np.asarray(u, dtype=np.float64)
        w = self._w.get(self._key(x, y))
        if w is None:
            return np.minimum((u * self.K).astype(np.int64), self.K - 1)
        j = np.searchsorted(w, u * float(w[-1]), side="right")
        return np.minimum(j, self.K - 1).astype(np.int64)
