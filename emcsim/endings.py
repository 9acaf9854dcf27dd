"""How a command ends on a signal: Ctrl-C (SIGINT) and SIGTERM alike, each with its code.

The command line turns SIGTERM into :class:`Terminated`, a :class:`KeyboardInterrupt`, for
as long as a command runs (:func:`sigterm_raises`), so the code that stops the workers and
keeps what is stored on Ctrl-C does the same on SIGTERM: one line with the count of stored
episodes, no traceback, no worker or semaphore left behind. The exit code is
``128 + signal`` (:func:`exit_code`): 130 for SIGINT, 143 for SIGTERM.

A signal's exception is raised wherever the main thread's Python code runs, and C code that
calls back into Python can lose it: numba boxing a structure reference to return it, for
one, raises ``TypeError: StructRefProxy._numba_box_() missing 2 required positional
arguments`` when the handler's exception interrupts it. So the handlers also record the
signal, and :func:`interrupt_of` gives the interrupt that any exception raised after it
stands for.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "exit_code", "interrupt_of", "signal_name", "signals_ignored",
           "signum_of", "sigterm_raises"]

#: The signals received while a command ran (:func:`sigterm_raises`), newest last.
_received: list[int] = []


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived while a command ran (handled like Ctrl-C)."""

    signum = signal.SIGTERM


def signum_of(exc: BaseException) -> int:
    """The signal an interrupt stands for: SIGTERM for :class:`Terminated` (or an exception
    that carries ``signum``), else SIGINT."""
    return int(getattr(exc, "signum", signal.SIGINT))


def exit_code(exc: BaseException) -> int:
    """``128 + signal``: 130 after Ctrl-C, 143 after SIGTERM."""
    return 128 + signum_of(exc)


def signal_name(exc: BaseException) -> str:
    """``"interrupted"`` (Ctrl-C) or ``"terminated (SIGTERM)"``."""
    return "terminated (SIGTERM)" if signum_of(exc) == signal.SIGTERM else "interrupted"


def _raise_terminated(signum: int, frame: object) -> None:
    _received.append(signal.SIGTERM)
    raise Terminated()


def _raise_interrupted(signum: int, frame: object) -> None:
    _received.append(signal.SIGINT)
    raise KeyboardInterrupt


def interrupt_of(exc: BaseException) -> KeyboardInterrupt | None:
    """The interrupt ``exc`` is (itself), or stands for: a :class:`Terminated` or a
    ``KeyboardInterrupt`` when a signal arrived while the command ran (inside
    :func:`sigterm_raises`) and C code raised ``exc`` in place of the handler's exception;
    None when ``exc`` is an error of its own."""
    if isinstance(exc, KeyboardInterrupt):
        return exc
    if not _received or not isinstance(exc, Exception):
        return None
    return Terminated() if _received[-1] == signal.SIGTERM else KeyboardInterrupt()


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` in the main thread, and both it and
    Ctrl-C (where Python's own handler has it) are recorded: an error that leaves the block
    after one arrived leaves it as the signal's interrupt (:func:`interrupt_of`). Elsewhere
    than in the main thread nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    old_int = signal.getsignal(signal.SIGINT)
    if old_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, _raise_interrupted)
    try:
        yield
    except Exception as caught:  # an error raised for a lost signal is the signal's interrupt
        exc = interrupt_of(caught)
        if exc is None:
            raise
        raise exc from caught
    finally:
        signal.signal(signal.SIGTERM, old)
        if old_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, old_int)
        _received.clear()


@contextlib.contextmanager
def signals_ignored() -> Iterator[None]:
    """Ignore a second Ctrl-C or SIGTERM while an interrupted command cleans up."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
