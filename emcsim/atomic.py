"""Atomic file output: write a temporary file beside the target, then ``os.replace``.

A reader never sees a half-written file, and a failure leaves the destination untouched
and no temporary file behind. The file gets the usual mode (0666 less the umask), not
``mkstemp``'s 0600.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "check_output_path"]

_SQLITE_MAGIC = b"SQLite format 3\x00"


def check_output_path(path: str | os.PathLike[str],
                      suffixes: tuple[str, ...] | None = None) -> Path:
    """Check that a file can be written at ``path`` before any work is done; return it.

    Missing parent folders are allowed (the writers create them). An existing SQLite file
    (a result store) is never a valid destination: writing a figure or an export over it
    would lose the stored episodes; nor is anything but a regular file (a device such as
    ``/dev/null``, a FIFO, a socket), which the atomic rename would replace.

    Parameters
    ----------
    path : path-like
    suffixes : tuple of str, optional
        The allowed suffixes, without the dot (``("png", "pdf")``), compared in lower case.

    Raises
    ------
    ValueError
        ``path`` is empty or a directory, not a regular file, has another suffix, a parent
        is not a directory, the folder is read-only, or ``path`` is an SQLite database. The
        message starts with the path.
    """
    if str(path) == "" or (isinstance(path, str) and not path.strip()):
        raise ValueError(f"{str(path)!r} is empty; allowed: a file path")
    out = Path(path)
    if out.is_dir():
        raise ValueError(f"{out}: is a directory; allowed: a file path")
    if out.exists() and not out.is_file():
        raise ValueError(f"{out}: is not a regular file ({_kind(out)}); allowed: a new file or "
                         "a regular file to replace")
    folder = out.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise ValueError(f"{out}: {folder} is not a directory; allowed: a path whose "
                         "parents are folders")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{out}: the folder {folder} is read-only; allowed: a file in a "
                         "folder this user can write")
    if out.is_file():
        try:
            with open(out, "rb") as fh:
                head = fh.read(len(_SQLITE_MAGIC))
        except OSError:
            head = b""
        if head == _SQLITE_MAGIC:
            raise ValueError(f"{out}: is an SQLite database (a result store?); allowed: "
                             "a new file or one that is not a store")
    if suffixes is not None and out.suffix.lstrip(".").lower() not in suffixes:
        shown = f"{out.suffix!r} is not a format this writes" if out.suffix else \
            "has no suffix, which names the format"
        raise ValueError(f"{out}: {shown}; allowed: a name ending in "
                         + ", ".join(f".{x}" for x in suffixes))
    return out


def _kind(path: Path) -> str:
    import stat

    try:
        mode = os.stat(path).st_mode
    except OSError:
        return "unreadable"
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path in the target's folder; replace the target on success.

    Parameters
    ----------
    path : path-like
        The destination; its folder must exist.
    suffix : str
        Suffix of the temporary file (some writers choose the format by suffix).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "a.txt") as tmp:
    ...     _ = tmp.write_text("hello")
    >>> (d / "a.txt").read_text()
    'hello'
    """
    out = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=suffix, dir=out.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
