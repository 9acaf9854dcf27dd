"""Progress of long work on stderr, with tqdm: a live bar on a terminal, plain lines in a log.

:func:`progress` opens a :class:`Progress`, a context manager around a :class:`tqdm.tqdm`
bar. On a terminal the bar is redrawn in place (rate and ETA from tqdm) and appears only
after half a second, so instant work shows none. On anything else (a file, a pipe, CI)
carriage returns would garble the log, so the same meter is written as one plain line
every :data:`LINE_INTERVAL_S` seconds and once more when the work ends (unless the last
line already showed the end). Nothing is written to stdout (``--json`` stays clean), and
when the work raises, no final line is written, so a refused input stays one line on
stderr. ``enabled=False`` (the CLI's ``--quiet``) writes nothing.

Examples
--------
>>> import io
>>> log = io.StringIO()
>>> with progress("run", total=3, unit="ep", stream=log) as bar:
...     for _ in range(3):
...         bar.update()
>>> log.getvalue().startswith("run: 3/3 ep (100%)")
True
"""

from __future__ import annotations

import sys
from types import TracebackType
from typing import Any, TextIO

from tqdm import tqdm
from tqdm.std import EMA

__all__ = ["COMPILE_NOTE", "LINE_INTERVAL_S", "Progress", "first_run_note", "progress"]

#: What the first episode says when numba's kernels are not in the cache yet.
COMPILE_NOTE = "compiling kernels (first run only, about 10-60 s)"

#: Seconds between two plain lines on a stream that is not a terminal.
LINE_INTERVAL_S = 5.0
#: Seconds before a terminal bar first appears (work shorter than this shows nothing).
BAR_DELAY_S = 0.5

_LINE_FORMAT = "{desc}: {n_fmt}/{total_fmt} {unit} ({percentage:.0f}%) [{elapsed}<{remaining}, " \
               "{rate_fmt}{postfix}]"
_LINE_FORMAT_OPEN = "{desc}: {n_fmt} {unit} [{elapsed}, {rate_fmt}{postfix}]"


class _Lines(tqdm):
    """tqdm for a log: each refresh is one plain line (no carriage return, no clearing)."""

    #: The count and description of the last line written (None before the first).
    last_line: tuple[int, str] | None = None

    def display(self, msg: str | None = None, pos: int | None = None) -> bool:
        if msg is None:  # tqdm asks to clear with msg="": nothing to clear in a log
            self.fp.write(self.__str__() + "\n")
            self.fp.flush()
            self.last_line = (self.n, self.desc)
        return True

    def close(self) -> None:
        if self.disable:
            return
        self.disable = True
        self._decr_instances(self)


class Progress:
    """A progress meter (see :func:`progress`); ``None`` of it shows when disabled.

    Attributes
    ----------
    n : int
        Units done so far.
    total : int or None
        Units expected (``None``: unknown, the meter counts and shows the rate only).
    """

    def __init__(self, desc: str, total: int | None = None, *, unit: str = "ep",
                 enabled: bool = True, stream: TextIO | None = None,
                 interval_s: float | None = None, first_note: str | None = None) -> None:
        self.n, self.total = 0, total
        self._bar: tqdm | None = None
        self._desc, self._warm = desc, False
        if not enabled:
            return
        fp = sys.stderr if stream is None else stream
        tty = bool(getattr(fp, "isatty", lambda: False)())
        if tty:
            self._bar = tqdm(total=total, desc=desc, unit=unit, file=fp, leave=True,
                             dynamic_ncols=True, delay=BAR_DELAY_S,
                             mininterval=0.2 if interval_s is None else interval_s)
        else:
            every = LINE_INTERVAL_S if interval_s is None else interval_s
            self._bar = _Lines(total=total, desc=desc, unit=unit, file=fp, leave=True,
                               delay=every, mininterval=every, maxinterval=every, miniters=1,
                               bar_format=_LINE_FORMAT if total is not None
                               else _LINE_FORMAT_OPEN)
            self._bar.miniters, self._bar.dynamic_miniters = 1, False
        if first_note:  # said at once: the first unit may take a while
            if tty:
                self._bar.set_description_str(f"{desc} ({first_note})", refresh=False)
                self._bar.delay = 0.0
                self._bar.refresh()
            else:
                fp.write(f"{desc}: {first_note}\n")
                fp.flush()

    @property
    def shown(self) -> bool:
        """Whether anything is written (``False`` when disabled)."""
        return self._bar is not None

    def update(self, n: int = 1) -> None:
        """``n`` more units done. The rate and the ETA count from the end of the first
        unit on: a first episode that compiles kernels or builds a world says nothing of
        the next ones."""
        self.n += n
        if self._bar is None:
            return
        if self._warm or n <= 0:
            self._bar.update(n)
            return
        self._warm = True
        self._restart_clock(n)

    def _restart_clock(self, n: int) -> None:
        """The first ``n`` units done: counted, but the rate and the ETA start from now
        (tqdm's smoothed rate restarted, and its plain rate ``(n - initial) / elapsed``
        told to leave them out), so the ETA shows ``?`` until the next unit; the elapsed
        time stays the whole; the description loses the first unit's note."""
        b = self._bar
        assert b is not None
        b.n += n
        b.initial = b.last_print_n = b.n
        b.last_print_t = b._time()
        b._ema_dn, b._ema_dt = EMA(b.smoothing), EMA(b.smoothing)
        b.set_description_str(self._desc, refresh=False)
        if b.last_print_t >= b.start_t + b.delay:  # a first unit longer than the delay
            b.refresh()

    def update_to(self, done: int, total: int | None = None) -> None:
        """``done`` units done in all (of ``total``, when it changes)."""
        if total is not None and total != self.total:
            self.set_total(total)
        self.update(done - self.n)

    def set_total(self, total: int | None) -> None:
        """Change the units expected."""
        self.total = total
        if self._bar is not None:
            self._bar.total = total
            if isinstance(self._bar, _Lines):
                self._bar.bar_format = _LINE_FORMAT if total is not None else _LINE_FORMAT_OPEN

    def describe(self, desc: str, *, postfix: str | None = None) -> None:
        """A new description (and postfix), shown now (a line in a log)."""
        if self._bar is None:
            return
        if postfix is not None:
            self._bar.set_postfix_str(postfix, refresh=False)
        self._bar.set_description_str(desc, refresh=False)
        if self._bar.n or isinstance(self._bar, _Lines):
            self._bar.refresh()

    def set_postfix(self, text: str) -> None:
        """Text after the rate (``cells 3/8``), shown at the next refresh."""
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def finish(self) -> None:
        """The work is done: the final meter (overall rate), then the bar is closed."""
        bar, self._bar = self._bar, None
        if bar is None:
            return
        if isinstance(bar, _Lines) and bar.last_line != (bar.n, bar.desc):
            bar._ema_dt = lambda: None  # the overall rate, as tqdm's own close shows it
            bar.display()  # (not again when the last line already showed the end)
        bar.close()  # a terminal bar: its final state, if it was shown at all

    def abort(self) -> None:
        """The work failed: close without a final line (a terminal bar is cleared)."""
        bar, self._bar = self._bar, None
        if bar is not None:
            bar.leave = False
            bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.finish()
        else:
            self.abort()


def progress(desc: str, total: int | None = None, *, unit: str = "ep", enabled: bool = True,
             stream: TextIO | None = None, **kwargs: Any) -> Progress:
    """A progress meter on stderr (``stream``): a tqdm bar on a terminal, else plain lines.

    Parameters
    ----------
    desc : str
        What runs (``"sweep latency 1a2b..."``).
    total : int, optional
        Units expected; ``None`` when unknown (adaptive work).
    unit : str
        The unit counted (``"ep"`` episodes, ``"frame"``).
    enabled : bool
        ``False`` writes nothing (``--quiet``).
    stream : text stream, optional
        Where to write (default: ``sys.stderr``, read when the meter opens).
    first_note : str, optional
        Said at once, until the first unit is done (``"compiling kernels (first run only,
        about 10-60 s)"``: :func:`first_run_note`).
    interval_s : float, optional
        Seconds between plain lines (default :data:`LINE_INTERVAL_S`) or between bar
        redraws on a terminal.
    """
    return Progress(desc, total, unit=unit, enabled=enabled, stream=stream, **kwargs)


def first_run_note() -> str | None:
    """:data:`COMPILE_NOTE` when numba's kernels are not cached yet (the first episode of
    this emcsim then compiles them; ``emcsim warmup`` does it ahead), else ``None``."""
    from emcsim._numba_cache import kernels_cached

    return None if kernels_cached() else COMPILE_NOTE
