"""The kernels of :mod:`emcsim.sim.agent_kernels` resolved to their compiled entry points.

The agent loop calls its kernels with arguments of fixed types, and numba's per-call typing
of the arguments would cost more than a 10-sample tick's evaluation, so each kernel is
resolved once per argument types (:func:`emcsim.control.fastcall.compiled_entry`) and kept:
:func:`kernels_for` gives an episode's :class:`AgentKernels`, :func:`bank_entries` the FIFO
bank's two entries and :func:`bank_decide_entry` a lone agent's decision with its bank.
"""

from __future__ import annotations

import numpy as np

from emcsim._jit import nb
from emcsim.control.fastcall import compiled_entry, entry_point, signature_of
from emcsim.control.mpc import EngineArrays, Scratch, plan_tick_regions
from emcsim.network.fleet import Fleet
from emcsim.sim.agent_arrays import AgentArrays
from emcsim.sim.agent_kernels import (
    arrive_exclusive,
    arrive_serve,
    decide,
    decide_enter,
    decide_serve,
    decide_up,
    downlinks,
    enter_bank,
    enter_serve,
    first_plan,
    serve,
    serve_batch,
    serve_samples,
    take_samples,
    uplinks,
)

__all__ = ["AgentKernels", "bank_decide_entry", "bank_entries", "kernels_for"]


#: The bank's kernels' compiled entry points, by kernel and by the types of the agent's and
#: the bank's arrays.
_BANK_ENTRIES: dict[tuple, object] = {}


def _bank_entry(kernel, ctx, bank, *args):
    """The compiled entry point of a kernel taking the agent's and the bank's arrays first
    (``args``: representative values of the rest), resolved once per their types."""
    key = (kernel, nb.typeof(ctx), nb.typeof(bank))
    got = _BANK_ENTRIES.get(key)
    if got is None:
        got = _BANK_ENTRIES[key] = entry_point(kernel, ctx, bank, *args)
    return got


def bank_entries(ctx, bank) -> tuple:
    """The compiled entry points of :func:`enter_bank` and :func:`enter_serve` for these
    arrays' types."""
    srv = np.zeros(1, dtype=np.int64)
    return (_bank_entry(enter_bank, ctx, bank, srv, 0.0, 0.0, 0.0),
            _bank_entry(enter_serve, ctx, bank, srv, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0))


def bank_decide_entry(ctx, bank):
    """The compiled entry point of :func:`decide_enter` for these arrays' types (resolved,
    and compiled on a cold cache, by a lone agent with FIFO servers only)."""
    return _bank_entry(decide_enter, ctx, bank, 0.0, 0.0, 0.0, False, 1, 0, 0.0, 0.0)


#: The kernels :class:`AgentKernels` offers that are None where the fleet cannot use them.
_OPTIONAL = ("serve", "serve_batch", "serve_samples", "take_samples", "uplinks",
             "downlinks", "arrive_exclusive", "arrive_serve", "decide_up", "decide_serve")


class AgentKernels:
    """The kernels of an episode, resolved to their compiled entry points
    (:func:`emcsim.control.fastcall.entry_point`): the agent loop calls them with arguments
    of fixed types, and numba's per-call typing of the arguments would cost more than a
    10-sample tick's evaluation. Resolving takes a few hundred microseconds, so the
    resolved kernels are kept per argument types (:func:`kernels_for`).

    Each kernel is resolved when first read (compiled then on a cold cache): an agent's
    path uses some of them (a lone agent's exclusive servers :func:`decide_serve`, not
    :func:`decide_up` nor :func:`decide`), and each is a compiled library of its own. A
    kernel this fleet's sampling and sensing cannot use is None."""

    def __init__(self, a: EngineArrays, ctx: AgentArrays, pose0: np.ndarray, fleet: Fleet,
                 kernel_samples: bool, sc_server: Scratch) -> None:
        x, y, th = (float(v) for v in pose0)
        specs = {"first_plan": (first_plan, ctx, x, y, th),
                 "decide": (decide, ctx, x, y, th, False, 1, 0)}
        self._specs = specs
        if fleet.n:
            self._servers_kernels(a, ctx, fleet, kernel_samples, sc_server, x, y, th)
        for name, (kernel, *args) in specs.items():  # the types only: no array is kept
            specs[name] = kernel, signature_of(*args)
        for name in _OPTIONAL:  # those in specs stay unset: __getattr__ resolves them
            if name not in specs:
                setattr(self, name, None)
        if "plan_tick_regions" not in specs:
            self.plan_tick_regions = plan_tick_regions

    def _servers_kernels(self, a: EngineArrays, ctx: AgentArrays, fleet: Fleet,
                         kernel_samples: bool, sc_server: Scratch, x: float, y: float,
                         th: float) -> None:
        """The servers' kernels of this fleet's sampling and sensing, into ``_specs``."""
        specs = self._specs
        srv = np.zeros(1, dtype=np.int64)  # an argument of the type the loop passes
        specs["uplinks"] = (uplinks, ctx, srv, 0.0, 0.0)
        specs["decide_up"] = (decide_up, ctx, x, y, th, False, 1, 0, 0.0, 0.0)
        specs["downlinks"] = (downlinks, ctx, 0, 0)
        if fleet.exclusive:
            specs["arrive_exclusive"] = (arrive_exclusive, ctx, srv, 0.0, 0.0, 0.0)
            if kernel_samples and fleet.known is None:  # (exclusive: one agent)
                specs["arrive_serve"] = (arrive_serve, ctx, srv, 0.0, 0.0, 0.0, x, y, th,
                                         False, 0)
                specs["decide_serve"] = (decide_serve, ctx, x, y, th, False, 1, 0, 0.0, 0.0)
        if fleet.known is None:
            if kernel_samples:
                specs["serve"] = (serve, ctx, x, y, th, False, 0, 0, 0)
                specs["serve_batch"] = (serve_batch, ctx, x, y, th, False, 0, 0)
            else:
                specs["serve_samples"] = (serve_samples, ctx, x, y, th, False, 0, 0, 0)
        else:
            if kernel_samples:
                specs["take_samples"] = (take_samples, ctx, x, y, 0, 0)
            specs["plan_tick_regions"] = (plan_tick_regions, a, fleet.known[0], x, y, th,
                                          srv, sc_server)

    def __getattr__(self, name: str):
        spec = self.__dict__.get("_specs", {}).get(name)
        if spec is None:
            raise AttributeError(name)
        got = compiled_entry(*spec)
        setattr(self, name, got)
        return got


#: Resolved kernels by the numba type of the agent's arrays (which holds every argument
#: type but the region maps'), the type of the servers' region maps (if any), and the
#: fleet's sampling (in the kernels or not), size (none or some) and exclusive servers.
_KERNELS: dict[tuple, AgentKernels] = {}


def kernels_for(a: EngineArrays, ctx: AgentArrays, pose0: np.ndarray, fleet: Fleet,
                kernel_samples: bool, sc_server: Scratch) -> AgentKernels:
    """The :class:`AgentKernels` of an agent's argument types (resolved on first use).

    Parameters
    ----------
    a : EngineArrays
        The engine arrays of the episode's first route.
    ctx : AgentArrays
        An agent's arrays (their types are every kernel's argument types).
    pose0 : ndarray, shape (3,)
        That agent's start pose.
    fleet : Fleet
        The episode's fleet (its sensing and servers choose the kernels).
    kernel_samples : bool
        The servers' samples are drawn in the kernels (uniform, or a history prior).
    sc_server : Scratch
        The servers' scratch.

    Returns
    -------
    AgentKernels
    """
    regions = fleet.known is not None and fleet.n > 0
    key = (nb.typeof(ctx), nb.typeof(fleet.known[0]) if regions else None,
           kernel_samples, fleet.n > 0, fleet.exclusive)
    got = _KERNELS.get(key)
    if got is None:
        got = _KERNELS[key] = AgentKernels(a, ctx, pose0, fleet, kernel_samples, sc_server)
    return got
