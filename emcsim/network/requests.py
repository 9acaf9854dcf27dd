"""Request models: what an agent's request asks of an edge server and what its reply carries.

Paper IV-E and V-A scenario 5; the choices are stated in ``docs/model.md``.

``network.request_model`` selects one of:

``"anytime"``
    The request is an anytime computation. From its start it holds the server's processor
    and computes samples at the server's rate, ``c_i`` per replan period ``T``, until its
    send time ``t_send`` or until its sample budget is done. Its reply carries
    ``n = floor(c_i * tau / T)`` samples for ``tau`` s of processor time. It has no service
    time of its own: at low utilisation it almost never waits.
``"mm1"``
    The paper's semantics: the request is a customer of the server's M/M/1 queue. It waits
    for the work ahead of it (background jobs and other agents' requests) and then needs its
    own service time, exponential with rate ``mu`` (``network.load_mu``); later arrivals
    wait behind it. Once served, the server computes samples for it at ``c_i`` per ``T``
    until ``t_send`` (or until the budget is done): the reply carries
    ``n = floor(c_i * (t_send - t_served) / T)``, so its samples shrink with the delay,
    and a request still queued at ``t_send`` gets no reply (IV-E: a reply whose delay plus
    retransmission time exceeds the period is discarded). Such a late request stays in the
    queue until served (``network.late_requests = "keep"``) or leaves it at ``t_send`` and
    frees the processor (``"drop"``, reneging at the deadline).
``"mm1_virtual"``
    The paper's analytical simulation read literally: the request experiences the sojourn
    of a customer arriving now (the wait ``V`` plus its own exp(``mu``) service) but adds
    no work, so the delay comes from a queue loaded by the background alone and is
    exactly Exp(``mu - lambda``) under FIFO whatever the agents do. FIFO only.
``"auto"`` (the default)
    ``"mm1"`` when the scenario has background load (``load_lambda > 0``, scenario 5),
    ``"anytime"`` otherwise (scenarios 1-4, whose servers the paper keeps unloaded).

``network.request_samples`` is the per-request budget ``b``: a request asks for at most
``b`` samples and releases the processor (anytime) or ends its computation (mm1) when they
are computed, ``b T / c_i`` s after it starts; its reply is sent then, not at ``t_send``.
``0`` means unbounded (the reply is sent at ``t_send``).

The result of a request is a *sample code*: ``n >= 1`` samples, :data:`NO_WINDOW` (0: it
was served but the time left was too short for one sample) or :data:`QUEUE_WAIT` (-1: it
got no processor time before ``t_send``; in the mm1 models, its service had not ended).
"""

from __future__ import annotations

import math

__all__ = ["NO_WINDOW", "QUEUE_WAIT", "REQUEST_MODELS", "budget_time", "resolve",
           "sample_count", "served_window"]

#: The values of ``network.request_model``.
REQUEST_MODELS = ("auto", "anytime", "mm1", "mm1_virtual")

#: Sample code: the request received no processor time before its send time.
QUEUE_WAIT = -1
#: Sample code: processor time, but too little for one sample.
NO_WINDOW = 0


def resolve(model: str, load_lambda: float) -> str:
    """The request model in effect: ``"auto"`` becomes ``"mm1"`` with background load,
    ``"anytime"`` without."""
    if model == "auto":
        return "mm1" if load_lambda > 0.0 else "anytime"
    return model


def budget_time(budget: int, capacity: float, period: float) -> float:
    """Processor time (s) that ``budget`` samples take at ``capacity`` samples per
    ``period``; ``inf`` for an unbounded budget (0) or a server of capacity 0."""
    if budget <= 0 or capacity <= 0:
        return math.inf
    return budget * period / capacity


def sample_count(capacity: float, tau: float, period: float, budget: int) -> int:
    """The sample code of an anytime request that received ``tau`` s of processor time:
    ``floor(c_i tau / T)`` (capped at the budget), or :data:`QUEUE_WAIT` when ``tau = 0``."""
    if tau <= 0.0:
        return QUEUE_WAIT
    n = int(math.floor(capacity * tau / period + 1e-9))
    return min(n, budget) if budget > 0 else n


def served_window(t_served: float, t_send: float, capacity: float, period: float,
                  budget: int) -> tuple[float, int]:
    """When an M/M/1 request's computation ends and its sample code.

    Served at ``t_served``, the server computes samples at ``capacity`` per ``period``
    until ``t_send`` or until ``budget`` samples are done.

    Returns
    -------
    t_end : float
        When the reply is sent (``t_send``, or earlier when the budget is done first).
    code : int
        Samples (``>= 1``), :data:`NO_WINDOW`, or :data:`QUEUE_WAIT` when the service
        ended at or after ``t_send``.
    """
    left = t_send - t_served
    if left <= 0.0:
        return t_send, QUEUE_WAIT
    need = budget_time(budget, capacity, period)
    if need < left:
        return t_served + need, budget
    return t_send, sample_count(capacity, left, period, budget)
