"""How a command ends on a signal: Ctrl-C (SIGINT) and SIGTERM alike, each with its code.

The command line turns SIGTERM into :class:`Terminated`, a :class:`KeyboardInterrupt`, for
as long as a command runs (:func:`sigterm_raises`), so the code that stops the workers and
keeps what is stored on Ctrl-C does the same on SIGTERM: one line with the count of stored
episodes, no traceback, no worker or semaphore left behind. The exit code is
``128 + signal`` (:func:`exit_code`): 130 for SIGINT, 143 for SIGTERM.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "exit_code", "signal_name", "signals_ignored", "signum_of",
           "sigterm_raises"]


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
    raise Terminated()


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` in the main thread (elsewhere, and
    where signals cannot be set, nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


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
