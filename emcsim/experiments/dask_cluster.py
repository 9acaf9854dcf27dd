"""A Dask cluster's checks for a sweep: the scheduler address's form, the connection, the
first worker, and whether a worker runs this emcsim (:class:`ClusterError` otherwise);
:class:`~emcsim.experiments.executors._Pool` uses them on a cluster."""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import emcsim
from emcsim.config import ConfigError
from emcsim.validation import show

__all__ = ["FIRST_WORKER_S", "ClusterError", "check_scheduler"]


class ClusterError(ConfigError):
    """A Dask scheduler address that is malformed or cannot be reached, or a worker that
    cannot run this emcsim. ``address`` and ``detail`` give the parts of the message."""

    def __init__(self, address: Any, detail: str) -> None:
        super().__init__(f"scheduler: {show(address)} {detail}")
        self.address, self.detail = address, detail



_SCHEDULER = re.compile(r"(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|"
                        r"[A-Za-z0-9][A-Za-z0-9._-]*):(?P<port>[0-9]+)")
_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_SCHEDULER_ALLOWED = ("allowed: tcp://HOST:PORT (or tls://, ws://, wss://, ucx://; "
                      "HOST:PORT means tcp), PORT in 1..65535")


def check_scheduler(address: Any) -> str:
    """Check the form of a Dask scheduler address (nothing is contacted); return it.

    Raises
    ------
    ClusterError
        Not a string, empty, an unknown scheme, no port or a port outside 1..65535.
    """
    if not isinstance(address, str) or not address.strip():
        raise ClusterError(address, f"is not a scheduler address; {_SCHEDULER_ALLOWED}")
    if address.startswith("inproc://") and len(address) > len("inproc://"):
        return address  # an in-process cluster (LocalCluster(processes=False))
    m = _SCHEDULER.fullmatch(address)
    if m is None or (m["scheme"] is not None and m["scheme"] not in _SCHEMES):
        raise ClusterError(address, f"is not a scheduler address; {_SCHEDULER_ALLOWED}")
    if not 1 <= int(m["port"]) <= 65535:
        raise ClusterError(address, f"has port {int(m['port'])}; {_SCHEDULER_ALLOWED}")
    return address


def _require_dask(scheduler: str) -> Any:
    """The ``distributed`` module, or an ImportError that says how to install it."""
    try:
        import distributed
    except ImportError:
        raise ImportError(f"scheduler={scheduler!r} needs dask.distributed; install it "
                          "with: pip install 'dask[distributed]'") from None
    return distributed


def _identity() -> tuple[str, str]:
    """This process's emcsim: (version, source hash)."""
    from emcsim._numba_cache import source_hash

    return emcsim.__version__, source_hash()


def _probe() -> Callable[[], tuple[str, str, str]]:
    """A function that reports a worker's emcsim. Defined in a closure so that cloudpickle
    sends it by value: it loads on a worker without emcsim and says so."""

    def probe() -> tuple[str, str, str]:
        try:
            import emcsim as mod
            from emcsim._numba_cache import source_hash

            return "ok", mod.__version__, source_hash()
        except Exception as exc:  # noqa: BLE001 - the report is the point
            return "error", f"{type(exc).__name__}: {exc}", ""

    return probe


#: How long a sweep waits for a Dask cluster's first worker by default, s (``emcsim sweep
#: --worker-wait``).
FIRST_WORKER_S = 30.0


def _connect(distributed: Any, address: str) -> tuple[Any, list[str]]:
    """A client of the scheduler and the first line of each warning Dask gave while it
    connected (its version check; said only once the workers are known to run this
    emcsim, so a worker that cannot is one line), or ClusterError (the connect timeout is
    Dask's ``distributed.comm.timeouts.connect``, 30 s by default)."""
    import logging
    import warnings

    quiet = [logging.getLogger(n) for n in ("distributed", "distributed.client",
                                             "distributed.comm", "distributed.core")]
    levels = [lg.level for lg in quiet]
    for lg in quiet:
        lg.setLevel(logging.CRITICAL)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            client = distributed.Client(address, set_as_default=False)
        said = [str(w.message).strip().splitlines()[0] for w in caught
                if str(w.message).strip()]
        return client, list(dict.fromkeys(said))
    except (OSError, TimeoutError) as exc:
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise ClusterError(address, f"cannot be reached ({reason}); allowed: the address of "
                           "a running Dask scheduler") from None
    finally:
        for lg, lv in zip(quiet, levels, strict=True):
            lg.setLevel(lv)


def _first_worker(client: Any, address: str, wait_s: float) -> None:
    """Wait up to ``wait_s`` seconds for the cluster's first worker, or ClusterError."""
    if client.scheduler_info(n_workers=-1).get("workers"):
        return
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except TimeoutError:
        raise ClusterError(address, f"has no worker after {wait_s:g} s; allowed: a scheduler "
                           f"with at least one worker (start one with: dask worker {address}), "
                           "or a longer wait (--worker-wait S)") from None
