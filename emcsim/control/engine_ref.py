"""The engine arrays and scratch behind one reference, for the kernels of the E-MPC agent.

:class:`~emcsim.control.mpc.EngineArrays` is a NamedTuple of 34 fields, 16 of them arrays.
numba holds a tuple by value: reading it out of a structure (the agent's
:class:`~emcsim.sim.agent_arrays.AgentArrays`) or passing it to a function that is not
inlined takes a reference to each of its arrays and gives them back after, two atomic
operations an array, about a tenth of an E-MPC tick in all (``py-spy --native``).
:class:`EngineRef` holds the same fields behind one reference: a field is read when used,
and passing it moves one pointer. The kernels read its fields by the same names
(``a.bx``, ``a.sdf``, ...), so every engine function compiles for either; the values are
the same, so are the results. :class:`ScratchRef` does the same for
:class:`~emcsim.control.mpc.Scratch` (8 arrays).
"""

from __future__ import annotations

from numba.core import types
from numba.experimental import structref

from emcsim._jit import nb
from emcsim.control.mpc import EngineArrays, Scratch

__all__ = ["EngineRef", "ScratchRef", "engine_ref", "scratch_ref"]


@structref.register
class EngineRefType(types.StructRef):
    """numba type of :class:`EngineRef`."""

    def preprocess_fields(self, fields):  # noqa: D102 - numba's hook
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class EngineRef(structref.StructRefProxy):
    """:class:`~emcsim.control.mpc.EngineArrays`' fields behind one reference (built by
    :func:`engine_ref`)."""


structref.define_proxy(EngineRef, EngineRefType, list(EngineArrays._fields))


@nb.njit(cache=True)
def _engine_ref(bx, by, actions, steer, ref, spacing, step_len, gx, gy, weights, sight_range,
                d_safe, r_car, r_check, sdf, res, boxes, speed, wheelbase, period, goal_tol,
                extra, regions, region_speed, region_penalty, dt, reach, width, height, edges,
                offsets, pbox, scale, ref_gap):
    return EngineRef(bx, by, actions, steer, ref, spacing, step_len, gx, gy, weights,
                     sight_range, d_safe, r_car, r_check, sdf, res, boxes, speed, wheelbase,
                     period, goal_tol, extra, regions, region_speed, region_penalty, dt,
                     reach, width, height, edges, offsets, pbox, scale, ref_gap)


def engine_ref(a: EngineArrays) -> EngineRef:
    """An :class:`EngineRef` of ``a``'s fields (the same arrays, not copies)."""
    return _engine_ref(*a)


@structref.register
class ScratchRefType(types.StructRef):
    """numba type of :class:`ScratchRef`."""

    def preprocess_fields(self, fields):  # noqa: D102 - numba's hook
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class ScratchRef(structref.StructRefProxy):
    """:class:`~emcsim.control.mpc.Scratch`'s arrays behind one reference (built by
    :func:`scratch_ref`)."""


structref.define_proxy(ScratchRef, ScratchRefType, list(Scratch._fields))


@nb.njit(cache=True)
def _scratch_ref(seg, traj, row, costs, collides, feats, bound, rank):
    return ScratchRef(seg, traj, row, costs, collides, feats, bound, rank)


def scratch_ref(sc: Scratch) -> ScratchRef:
    """A :class:`ScratchRef` of ``sc``'s arrays (the same arrays, not copies)."""
    return _scratch_ref(*sc)
