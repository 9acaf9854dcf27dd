"""One-way link delays: distributions that draw one uniform per message.

A delay model maps a uniform ``u`` in ``[0, 1)`` to a one-way delay in seconds by its
inverse CDF (:meth:`quantile`), ``inf`` for a lost message. :meth:`sample` draws
``rng.random(size)`` and maps it, so a message consumes exactly one uniform whatever the
model, and two models driven by one stream stay aligned (common random numbers):

* :class:`HarqProfile`: a hybrid-ARQ ladder (paper IV-B), delivery at one of a few
  latencies, or loss;
* :class:`HistogramDelay`: an empirical distribution as a histogram (piecewise-uniform
  density over its bins), with a loss probability;
* :class:`SampleDelay`: the empirical distribution of measured delays (each measured
  value equally likely), with a loss probability;
* :class:`BandedDelay`: one of those per band of distance to the server
  (position-dependent latency); its :meth:`~BandedDelay.band` picks the band.

Every constructor validates its values and raises :class:`ValueError` with one line that
names the field; :mod:`emcsim.network.profiles` reads them from a profile file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["BandedDelay", "HarqProfile", "HistogramDelay", "SampleDelay"]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _check_loss(loss: float) -> float:
    loss = float(loss)
    if not math.isfinite(loss) or not 0.0 <= loss < 1.0:
        raise ValueError(f"loss: {loss!r} is outside [0, 1); allowed: a probability below 1 "
                         "(some messages must arrive)")
    return loss


@dataclass(frozen=True)
class HarqProfile:
    """A HARQ latency ladder: where a message arrives, or that it is lost.

    Attributes
    ----------
    name : str
        Label, e.g. ``"A"``.
    latencies_s : tuple of float
        One-way latency (s) of the first transmission and of each
        retransmission; non-negative, finite and strictly increasing.
    probs : tuple of float
        ``probs[k]`` is the probability that the message is delivered at
        ``latencies_s[k]`` (not cumulative); same length as ``latencies_s``.
    loss : float
        Probability that the message is never delivered.
        ``sum(probs) + loss`` must be 1 within 1e-9.

    Examples
    --------
    A user-defined mmWave ladder (lower latencies, same reliability):

    >>> mm = HarqProfile("mmWave", (0.5e-3, 1.5e-3), (0.99, 0.0099), 0.0001)
    >>> float(mm.sample(np.random.default_rng(0))) in (0.5e-3, 1.5e-3, float("inf"))
    True
    """

    name: str
    latencies_s: tuple[float, ...]
    probs: tuple[float, ...]
    loss: float

    def __post_init__(self) -> None:
        lat = tuple(float(v) for v in self.latencies_s)
        probs = tuple(float(v) for v in self.probs)
        object.__setattr__(self, "latencies_s", lat)
        object.__setattr__(self, "probs", probs)
        object.__setattr__(self, "loss", float(self.loss))
        if len(lat) == 0:
            raise ValueError(f"latencies_s: {lat!r} is empty; allowed: at least one latency")
        if len(probs) != len(lat):
            raise ValueError(
                f"probs: {probs!r} has {len(probs)} entries; allowed: exactly "
                f"len(latencies_s) = {len(lat)} entries"
            )
        if any(not math.isfinite(v) or v < 0.0 for v in lat):
            raise ValueError(
                f"latencies_s: {lat!r} has a negative or non-finite value; "
                "allowed: finite values >= 0"
            )
        if any(b <= a for a, b in zip(lat, lat[1:], strict=False)):
            raise ValueError(
                f"latencies_s: {lat!r} is not strictly increasing; allowed: "
                "first transmission first, each retransmission later than the previous"
            )
        if any(not math.isfinite(p) or p < 0.0 or p > 1.0 for p in probs):
            raise ValueError(f"probs: {probs!r} has a value outside [0, 1]; allowed: [0, 1]")
        if not math.isfinite(self.loss) or not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss: {self.loss!r} is outside [0, 1]; allowed: [0, 1]")
        total = math.fsum(probs) + self.loss
        if abs(total - 1.0) > 1e-9:
            raise ValueError(
                f"probs: sum(probs) + loss = {total!r} (probs={probs!r}, loss={self.loss!r}); "
                "allowed: sum(probs) + loss == 1 within 1e-9"
            )
        # the inverse CDF of sample(), built once (read-only; not fields)
        object.__setattr__(self, "_cum", _frozen(np.cumsum(probs)))
        object.__setattr__(self, "_values", _frozen(np.append(np.asarray(lat), np.inf)))

    @property
    def reliability(self) -> float:
        """Probability that a message is delivered at all, ``1 - loss``."""
        return 1.0 - self.loss

    def quantile(self, u: np.ndarray) -> np.ndarray:
        """The latencies (s; ``inf``: lost) of uniforms ``u`` by the inverse CDF."""
        # u < cum[0] -> first transmission; u >= cum[-1] (prob. = loss) -> lost.
        return self._values[np.searchsorted(self._cum, u, side="right")]

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None
               ) -> float | np.ndarray:
        """Draw one-way latencies by inverse CDF.

        Exactly one uniform ``rng.random()`` is consumed per message (so
        ``size`` messages consume ``prod(size)`` uniforms), whatever the
        outcome; streams therefore stay aligned across profiles.

        Parameters
        ----------
        rng : numpy.random.Generator
            The named stream to draw from.
        size : int or tuple of int, optional
            Number (shape) of messages; ``None`` draws one and returns a float.

        Returns
        -------
        float or ndarray
            Latencies in seconds; ``np.inf`` for a lost message.
        """
        out = self.quantile(rng.random(size))
        return float(out) if size is None else out

    def describe(self) -> str:
        """One line: ``HARQ A``."""
        return f"HARQ {self.name}"


@dataclass(frozen=True)
class HistogramDelay:
    """An empirical one-way delay distribution given as a histogram.

    A delivered message's delay is uniform within its bin; bin ``k`` (between
    ``edges_s[k]`` and ``edges_s[k + 1]``) holds the share ``weights[k] / sum(weights)`` of
    the delivered messages, and ``loss`` of all messages are lost.

    Attributes
    ----------
    name : str
    edges_s : tuple of float
        Bin edges, s: at least two, finite, >= 0 and strictly increasing.
    weights : tuple of float
        One per bin, >= 0 (counts or probabilities), with a positive sum.
    loss : float
        Probability that a message is never delivered, in ``[0, 1)``.

    Examples
    --------
    >>> h = HistogramDelay("rtt/2", (0.001, 0.002, 0.004), (3.0, 1.0), 0.0)
    >>> h.quantile(np.array([0.0, 0.375, 0.75, 0.875])).tolist()
    [0.001, 0.0015, 0.002, 0.003]
    """

    name: str
    edges_s: tuple[float, ...]
    weights: tuple[float, ...]
    loss: float = 0.0

    def __post_init__(self) -> None:
        edges = tuple(float(v) for v in self.edges_s)
        weights = tuple(float(v) for v in self.weights)
        object.__setattr__(self, "edges_s", edges)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "loss", _check_loss(self.loss))
        if len(edges) < 2:
            raise ValueError(f"edges: {list(edges)!r} has {len(edges)} values; allowed: at "
                             "least two bin edges")
        if any(not math.isfinite(v) or v < 0.0 for v in edges):
            raise ValueError(f"edges: {list(edges)!r} has a negative or non-finite delay; "
                             "allowed: finite delays >= 0")
        if any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
            raise ValueError(f"edges: {list(edges)!r} is not strictly increasing; allowed: "
                             "ascending bin edges")
        if len(weights) != len(edges) - 1:
            raise ValueError(f"weights: {list(weights)!r} has {len(weights)} values; allowed: "
                             f"one per bin, {len(edges) - 1}")
        if any(not math.isfinite(w) or w < 0.0 for w in weights):
            raise ValueError(f"weights: {list(weights)!r} has a negative or non-finite value; "
                             "allowed: counts or probabilities >= 0")
        total = math.fsum(weights)
        if total <= 0.0:
            raise ValueError(f"weights: {list(weights)!r} has no mass; allowed: at least one "
                             "bin with a positive count")
        p = np.asarray(weights) / total * (1.0 - self.loss)
        cum = np.concatenate(([0.0], np.cumsum(p)))
        cum[-1] = 1.0 - self.loss  # no rounding of the sum turns a delivery into a loss
        object.__setattr__(self, "_cum", _frozen(cum))
        object.__setattr__(self, "_p", _frozen(p))
        object.__setattr__(self, "_edges", _frozen(np.asarray(edges)))

    @property
    def probabilities(self) -> np.ndarray:
        """Each bin's probability (of all messages; the rest, ``loss``, are lost)."""
        return self._p

    def quantile(self, u: np.ndarray) -> np.ndarray:
        """The delays (s; ``inf``: lost) of uniforms ``u`` by the inverse CDF."""
        u = np.asarray(u, dtype=np.float64)
        cum, p, e = self._cum, self._p, self._edges
        k = np.searchsorted(cum[1:], u, side="right")  # the bin whose mass holds u
        lost = k >= len(p)
        kk = np.minimum(k, len(p) - 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(p[kk] > 0.0, (u - cum[kk]) / p[kk], 0.0)
        out = e[kk] + np.clip(frac, 0.0, 1.0) * (e[kk + 1] - e[kk])
        return np.where(lost, np.inf, out)

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None
               ) -> float | np.ndarray:
        """Draw delays (s), one uniform per message (:meth:`HarqProfile.sample`)."""
        out = self.quantile(rng.random(size))
        return float(out) if size is None else out

    def describe(self) -> str:
        """One line: ``histogram rtt/2 (12 bins)``."""
        return f"histogram {self.name} ({len(self.weights)} bins)"


@dataclass(frozen=True)
class SampleDelay:
    """The empirical distribution of measured one-way delays.

    A delivered message's delay is one of the measured ``values_s``, each equally likely
    (resampling the measurements); ``loss`` of all messages are lost.

    Examples
    --------
    >>> s = SampleDelay("drive test", (0.003, 0.001, 0.002, 0.002), 0.0)
    >>> s.quantile(np.array([0.0, 0.3, 0.6, 0.99])).tolist()
    [0.001, 0.002, 0.002, 0.003]
    """

    name: str
    values_s: tuple[float, ...]
    loss: float = 0.0

    def __post_init__(self) -> None:
        values = tuple(float(v) for v in self.values_s)
        object.__setattr__(self, "values_s", values)
        object.__setattr__(self, "loss", _check_loss(self.loss))
        if not values:
            raise ValueError("samples: [] is empty; allowed: at least one measured delay")
        bad = [v for v in values if not math.isfinite(v) or v < 0.0]
        if bad:
            raise ValueError(f"samples: {bad[0]!r} is a negative or non-finite delay; "
                             "allowed: finite delays >= 0")
        object.__setattr__(self, "_sorted", _frozen(np.sort(np.asarray(values))))

    def quantile(self, u: np.ndarray) -> np.ndarray:
        """The delays (s; ``inf``: lost) of uniforms ``u`` by the inverse CDF."""
        u = np.asarray(u, dtype=np.float64)
        x = self._sorted
        ok = 1.0 - self.loss
        k = np.minimum((u / ok * len(x)).astype(np.int64), len(x) - 1)
        return np.where(u >= ok, np.inf, x[np.maximum(k, 0)])

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None
               ) -> float | np.ndarray:
        """Draw delays (s), one uniform per message (:meth:`HarqProfile.sample`)."""
        out = self.quantile(rng.random(size))
        return float(out) if size is None else out

    def describe(self) -> str:
        """One line: ``samples drive test (1200 values)``."""
        return f"samples {self.name} ({len(self.values_s)} values)"


@dataclass(frozen=True)
class BandedDelay:
    """Position-dependent delays: one delay model per band of distance to the server.

    Band ``b`` holds the distances ``d`` with ``upper[b - 1] < d <= upper[b]`` (map units;
    the last bound may be ``inf``). A message drawn at distance ``d`` takes its band's model,
    still from one uniform: the band changes the mapping, not the stream.

    Attributes
    ----------
    upper : tuple of float
        The bands' upper bounds, strictly increasing, > 0 (``inf`` allowed last).
    delays : tuple
        One delay model per band (:class:`HarqProfile`, :class:`HistogramDelay`,
        :class:`SampleDelay`), or ``None`` for a band with no delay and no loss.
    """

    upper: tuple[float, ...]
    delays: tuple

    def __post_init__(self) -> None:
        up = tuple(float(v) for v in self.upper)
        object.__setattr__(self, "upper", up)
        object.__setattr__(self, "delays", tuple(self.delays))
        if not up or len(up) != len(self.delays):
            raise ValueError(f"bands: {len(up)} bounds for {len(self.delays)} delay models; "
                             "allowed: one upper bound per band, at least one band")
        if any(math.isnan(v) or v <= 0.0 for v in up) or any(math.isinf(v) for v in up[:-1]):
            raise ValueError(f"bands: upper bounds {list(up)!r} are not allowed; allowed: "
                             "positive distances (only the last band open-ended)")
        if any(b <= a for a, b in zip(up, up[1:], strict=False)):
            raise ValueError(f"bands: upper bounds {list(up)!r} are not strictly increasing; "
                             "allowed: the nearest band first")
        object.__setattr__(self, "_upper", _frozen(np.asarray(up)))

    @property
    def reach(self) -> float:
        """The farthest distance a band covers (map units; ``inf``: every distance)."""
        return self.upper[-1]

    def band(self, d: float | np.ndarray) -> np.ndarray:
        """The band index of distances ``d`` (the last band for a distance beyond it)."""
        return np.minimum(np.searchsorted(self._upper, d, side="left"), len(self.upper) - 1)

    def quantile_in(self, b: int, u: np.ndarray) -> np.ndarray:
        """Band ``b``'s delays (s) of uniforms ``u``."""
        d = self.delays[b]
        return np.zeros(np.shape(u)) if d is None else d.quantile(u)

    def scaled(self, s: float) -> BandedDelay:
        """The same bands with their bounds times ``s`` (the engine frame)."""
        return BandedDelay(tuple(v * s for v in self.upper), self.delays)

    def describe(self) -> str:
        """One line: ``3 distance bands``."""
        return f"{len(self.upper)} distance bands"
