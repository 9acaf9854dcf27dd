"""Calling numba kernels from the hot Python loop without per-call type dispatch.

numba's dispatcher types every argument on every call. For the engine's
:class:`~emcsim.control.mpc.EngineArrays` (a 26-field NamedTuple) and
:class:`~emcsim.control.mpc.Scratch` that costs about 3-5 us per call, more than a
10-sample tick's evaluation. The E-MPC agent loop calls its kernels tens of thousands of
times per episode with arguments of fixed types, so it resolves each kernel once per
episode, by numba's own typing of representative arguments, to the compiled entry point of
that signature (``Dispatcher.compile(sig)``: compiled or loaded from the cache once), and
calls that. The entry point is the same machine code the dispatcher would run; only the
per-call typing is skipped. The caller must keep passing arguments of the same types.
Under ``NUMBA_DISABLE_JIT=1`` the kernel is a plain function and is returned as it is.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba

__all__ = ["compiled_entry", "entry_point", "signature_of"]


def signature_of(*args: Any) -> tuple:
    """The numba types of ``args``: a signature for :func:`compiled_entry`, which keeps no
    reference to the arguments themselves.

    Parameters
    ----------
    *args
        Representative arguments of a kernel.
    """
    return tuple(numba.typeof(a) for a in args)


def compiled_entry(kernel: Any, sig: tuple) -> Callable[..., Any]:
    """The compiled entry point of ``kernel`` for the numba types ``sig`` (compiled, or
    loaded from the cache, on first use).

    Parameters
    ----------
    kernel : numba dispatcher (or a plain function under ``NUMBA_DISABLE_JIT``)
    sig : tuple of numba types
        As :func:`signature_of` gives them.
    """
    if not isinstance(kernel, numba.core.dispatcher.Dispatcher):
        return kernel
    return kernel.compile(sig)


def entry_point(kernel: Any, *args: Any) -> Callable[..., Any]:
    """The compiled entry point of ``kernel`` for the numba types of ``args``.

    Parameters
    ----------
    kernel : numba dispatcher (or a plain function under ``NUMBA_DISABLE_JIT``)
    *args
        Representative arguments: later calls must pass values of the same numba types.
    """
    return compiled_entry(kernel, signature_of(*args))
