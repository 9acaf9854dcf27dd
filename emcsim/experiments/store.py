"""The result store: one SQLite file of episode records, written by the sweep driver.

A store holds any number of sweeps. Each episode row is keyed by
``(scenario_hash, cell, replication, controller)``, where ``scenario_hash`` is the
content hash of the *base* (sweep) scenario and ``cell`` the index of the cell in
its grid; inserts are ``INSERT OR IGNORE``, so re-running a sweep never duplicates
a row. The record is kept whole as JSON, and its main numeric fields also as real
columns for SQL queries.

Only the driver process writes, one transaction per batch of rows, in WAL mode:
a process killed at any point (``kill -9``) leaves the file consistent, holding
exactly the batches committed before the kill.

Concurrency: any number of processes may open (and create) one store at the same time;
the schema is created once, inside an ``IMMEDIATE`` transaction, with a busy timeout and
retries. A sweep driver also takes the store's *writer lock* (:meth:`ResultStore.lock`, an
advisory ``flock`` on the file, released when the store is closed or the process dies), so
a second sweep into the same store is refused with :class:`StoreBusyError` instead of
computing every episode again. Readers never need the lock. A store the user cannot write
(or in a read-only folder) is refused for writing before anything is created beside it,
and opened read-only for reading.

The store's episodes as a table (``load_results``) and their export are in
:mod:`emcsim.experiments.results`.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import time
import urllib.parse
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from emcsim.validation import check_path

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no writer lock
    fcntl = None  # type: ignore[assignment]

__all__ = ["EpisodeRow", "ResultStore", "SCHEMA_VERSION", "STORE_FORMAT", "StoreBusyError",
           "StoreError", "check_store_path", "load_record"]


class StoreError(ValueError):
    """A result store path or file that cannot be used; the message names the path."""


class StoreBusyError(StoreError):
    """Another sweep holds the store's writer lock."""

#: The ``meta.format`` value that marks an emcsim result store.
STORE_FORMAT = "emcsim-result-store"
#: Version of the table layout below (2: the ``cars`` table). A version-1 store is read as
#: it is (its episodes are one car each) and gains the ``cars`` table when it is opened for
#: writing.
SCHEMA_VERSION = 2
_READABLE_VERSIONS = ("1", "2")

_SQLITE_MAGIC = b"SQLite format 3\x00"

#: Record fields copied into real columns of ``episodes`` (name, SQL type).
RECORD_COLUMNS: tuple[tuple[str, str], ...] = (
    ("valid", "INTEGER"),
    ("reason", "TEXT"),
    ("ticks", "INTEGER"),
    ("cost_to_go", "REAL"),
    ("path_length", "REAL"),
    ("blind_spot_ticks", "INTEGER"),
    ("min_clearance", "REAL"),
    ("samples_evaluated", "INTEGER"),
    ("replies_in_time", "INTEGER"),
    ("edge_samples", "INTEGER"),
)

_SCHEMA = f"""
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE runs (
    scenario_hash TEXT NOT NULL,
    emcsim_version TEXT NOT NULL,
    name TEXT NOT NULL,
    scenario_toml TEXT NOT NULL,
    created REAL NOT NULL,
    PRIMARY KEY (scenario_hash, emcsim_version)
);
CREATE TABLE episodes (
    scenario_hash TEXT NOT NULL,
    cell INTEGER NOT NULL,
    replication INTEGER NOT NULL,
    controller TEXT NOT NULL,
    cell_hash TEXT NOT NULL,
    overrides TEXT NOT NULL,
    seed INTEGER NOT NULL,
    emcsim_version TEXT NOT NULL,
    created REAL NOT NULL,
    {", ".join(f"{name} {kind}" for name, kind in RECORD_COLUMNS)},
    record TEXT NOT NULL,
    PRIMARY KEY (scenario_hash, cell, replication, controller)
) WITHOUT ROWID;
"""

#: Car fields copied into real columns of ``cars`` (name, SQL type).
CAR_COLUMNS: tuple[tuple[str, str], ...] = (
    ("route", "TEXT"),
    ("entry_s", "REAL"),
    ("valid", "INTEGER"),
    ("ticks", "INTEGER"),
    ("cost_to_go", "REAL"),
    ("edge_samples", "INTEGER"),
)

#: Every car of every episode (schema version 2): one row per car, keyed by its episode's
#: key and the car's index.
_CARS_TABLE = f"""
CREATE TABLE IF NOT EXISTS cars (
    scenario_hash TEXT NOT NULL,
    cell INTEGER NOT NULL,
    replication INTEGER NOT NULL,
    controller TEXT NOT NULL,
    car INTEGER NOT NULL,
    {", ".join(f"{name} {kind}" for name, kind in CAR_COLUMNS)},
    record TEXT NOT NULL,
    PRIMARY KEY (scenario_hash, cell, replication, controller, car)
) WITHOUT ROWID
"""


@dataclass(frozen=True)
class EpisodeRow:
    """One episode of a sweep, as handed to :meth:`ResultStore.add`.

    Attributes
    ----------
    scenario_hash : str
        Content hash of the base (sweep) scenario.
    cell : int
        Index of the cell in the sweep grid.
    replication : int
        Replication index r (the seed is the base seed + r).
    controller : str
        ``"mpc"`` or ``"empc"``.
    cell_hash : str
        Content hash of the cell scenario.
    overrides : dict
        The cell's dotted-key overrides.
    seed : int
        Replication seed.
    record : dict
        :meth:`emcsim.sim.result.EpisodeResult.record`.
    emcsim_version : str
        Version of the emcsim that computed the record.
    cars : tuple of dict
        :meth:`emcsim.sim.result.CarResult.record` of every car of the episode.
    """

    scenario_hash: str
    cell: int
    replication: int
    controller: str
    cell_hash: str
    overrides: dict[str, Any]
    seed: int
    record: dict[str, Any]
    emcsim_version: str
    cars: tuple[dict[str, Any], ...] = ()

    @property
    def key(self) -> tuple[int, int, str]:
        """``(cell, replication, controller)``, unique within a sweep."""
        return self.cell, self.replication, self.controller


def _dump_record(record: dict[str, Any]) -> str:
    """Strict JSON (SQLite's json functions read it): a non-finite float is null, and
    its value is kept under ``"_nonfinite"``."""
    bad = {k: repr(v) for k, v in record.items() if isinstance(v, float) and not math.isfinite(v)}
    out = {k: None if k in bad else v for k, v in record.items()}
    return json.dumps({**out, "_nonfinite": bad} if bad else out, allow_nan=False)


def load_record(text: str) -> dict[str, Any]:
    """A stored record's JSON text as the record (its non-finite floats restored)."""
    rec = json.loads(text)
    rec.update((k, float(v)) for k, v in rec.pop("_nonfinite", {}).items())
    return rec


def _real(value: Any) -> Any:
    """A record value as an SQL column value (NaN as NULL, bools as 0/1)."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class ResultStore:
    """An emcsim result store on one SQLite file.

    Parameters
    ----------
    path : str or path-like
        The store file; created (with its folder) when missing and ``create`` is true.
    create : bool
        Create a missing store; with ``False`` a missing file raises
        :class:`FileNotFoundError`.
    check : bool
        Run SQLite's ``quick_check`` on opening.

    Raises
    ------
    ValueError
        The file is not an emcsim result store, or it is corrupted; the message
        names the path. Nothing is written to such a file.
    """

    def __init__(self, path: str | Path, *, create: bool = True, check: bool = True) -> None:
        exists = check_store_path(path, write=create)
        self.path = Path(path)
        if not exists and not create:
            raise FileNotFoundError(f"{self.path}: no such result store")
        if exists:
            _check_magic(self.path)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        #: Opened read-only: ``create=False`` on a store this user cannot write.
        self.readonly = not create and not _writable(self.path)
        self._migrate = create  # a version-1 store gains its cars table when written to
        self._conn: sqlite3.Connection | None = None
        self._lock_fd: int | None = None
        try:
            conn = sqlite3.connect(self._uri(), uri=True, isolation_level=None, timeout=30.0)
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open the result store ({exc})") from None
        try:
            _retry_busy(lambda: self._open(conn, check))
        except sqlite3.OperationalError as exc:  # locked, read-only, ...
            conn.close()
            raise StoreError(f"{self.path}: cannot open the result store ({exc})") from None
        except sqlite3.DatabaseError as exc:
            conn.close()
            raise StoreError(f"{self.path}: corrupted result store ({exc})") from None
        except ValueError:
            conn.close()
            raise
        self._conn = conn

    def _uri(self) -> str:
        path = urllib.parse.quote(str(self.path.absolute()))
        if not self.readonly:
            return f"file:{path}"
        wal = Path(f"{self.path}-wal")
        if not wal.exists() or wal.stat().st_size == 0:
            return f"file:{path}?mode=ro&immutable=1"  # nothing to recover: create nothing
        return f"file:{path}?mode=ro"

    def _open(self, conn: sqlite3.Connection, check: bool) -> None:
        tables = _tables(conn)
        if not tables and not self.readonly:
            # a new store; another process may be creating it at this very moment
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("BEGIN IMMEDIATE")  # waits (busy timeout) for the other creator
            try:
                if not _tables(conn):
                    for stmt in _SCHEMA.strip().split(";"):
                        if stmt.strip():
                            conn.execute(stmt)
                    conn.execute(_CARS_TABLE)
                    conn.executemany("INSERT INTO meta VALUES (?, ?)",
                                     [("format", STORE_FORMAT),
                                      ("schema_version", str(SCHEMA_VERSION))])
                conn.execute("COMMIT")
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            tables = _tables(conn)
        meta = dict(conn.execute("SELECT key, value FROM meta")) if "meta" in tables else {}
        if meta.get("format") != STORE_FORMAT or not {"runs", "episodes"} <= tables:
            raise StoreError(f"{self.path}: not an emcsim result store "
                             f"(an SQLite database with tables {sorted(tables)})")
        if meta.get("schema_version") not in _READABLE_VERSIONS:
            raise StoreError(f"{self.path}: result store schema version "
                             f"{meta.get('schema_version')!r}; this emcsim reads "
                             f"versions {', '.join(_READABLE_VERSIONS)}")
        if check:
            problems = [r[0] for r in conn.execute("PRAGMA quick_check")]
            if problems != ["ok"]:
                raise StoreError(f"{self.path}: corrupted result store ("
                                 + "; ".join(problems[:3]) + ")")
        #: the store has a ``cars`` table (schema version 2)
        self.has_cars = "cars" in tables
        if not self.readonly:
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = NORMAL")
            if not self.has_cars and self._migrate:  # a version-1 store: add the cars table
                conn.execute("BEGIN IMMEDIATE")  # (its episodes stay as they are)
                try:
                    conn.execute(_CARS_TABLE)
                    conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'",
                                 (str(SCHEMA_VERSION),))
                    conn.execute("COMMIT")
                except BaseException:
                    conn.execute("ROLLBACK")
                    raise
                self.has_cars = True

    def lock(self) -> None:
        """Take the writer lock of this store (for the sweep driver); held until
        :meth:`close` or the end of the process.

        Raises
        ------
        StoreBusyError
            Another process (another sweep) holds it.
        """
        if fcntl is None or self._lock_fd is not None:
            return
        fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreBusyError(f"{self.path}: in use by another emcsim sweep; allowed: one "
                                 "sweep per store at a time (wait for it to finish, then run "
                                 "the same command to add what it did not)") from None
        except OSError:  # a file system without flock: run unlocked
            os.close(fd)
            return
        self._lock_fd = fd

    @property
    def conn(self) -> sqlite3.Connection:
        """The open connection (raises once closed)."""
        if self._conn is None:
            raise ValueError(f"{self.path}: the result store is closed")
        return self._conn

    # -- writing -----------------------------------------------------------
    def add_run(self, scenario_hash: str, name: str, scenario_toml: str,
                emcsim_version: str) -> None:
        """Record the scenario text of a sweep (once per scenario and emcsim version)."""
        with self._transaction() as conn:
            conn.execute("INSERT OR IGNORE INTO runs VALUES (?, ?, ?, ?, ?)",
                         (scenario_hash, emcsim_version, name, scenario_toml, time.time()))

    def add(self, rows: Iterable[EpisodeRow]) -> int:
        """Insert a batch of rows in one transaction, ignoring keys already stored.

        Returns
        -------
        int
            The number of rows inserted.
        """
        now = time.time()
        values = [
            (r.scenario_hash, r.cell, r.replication, r.controller, r.cell_hash,
             json.dumps(r.overrides, allow_nan=False), r.seed, r.emcsim_version, now,
             *(_real(r.record.get(name)) for name, _ in RECORD_COLUMNS),
             _dump_record(r.record))
            for r in rows
        ]
        if not values:
            return 0
        cars = [
            (r.scenario_hash, r.cell, r.replication, r.controller, int(c["car"]),
             *(_real(c.get(name)) for name, _ in CAR_COLUMNS), _dump_record(c))
            for r in rows for c in r.cars
        ]
        marks = ", ".join("?" * len(values[0]))
        with self._transaction() as conn:
            before = conn.total_changes
            conn.executemany(f"INSERT OR IGNORE INTO episodes VALUES ({marks})", values)
            added = conn.total_changes - before
            if cars:
                conn.executemany("INSERT OR IGNORE INTO cars VALUES ("
                                 + ", ".join("?" * len(cars[0])) + ")", cars)
            return added

    def _transaction(self) -> _Transaction:
        return _Transaction(self.conn)

    # -- reading -----------------------------------------------------------
    def done_keys(self, scenario_hash: str) -> set[tuple[int, int, str]]:
        """The ``(cell, replication, controller)`` keys stored for a sweep."""
        cur = self.conn.execute(
            "SELECT cell, replication, controller FROM episodes WHERE scenario_hash = ?",
            (scenario_hash,))
        return {(int(c), int(r), str(k)) for c, r, k in cur}

    def count(self, scenario_hash: str | None = None) -> int:
        """The number of stored episodes (of one sweep, or all)."""
        if scenario_hash is None:
            return int(self.conn.execute("SELECT count(*) FROM episodes").fetchone()[0])
        return int(self.conn.execute("SELECT count(*) FROM episodes WHERE scenario_hash = ?",
                                     (scenario_hash,)).fetchone()[0])

    def runs(self) -> list[dict[str, Any]]:
        """The stored sweeps: hash, emcsim version, name, scenario TOML, created time."""
        cur = self.conn.execute("SELECT scenario_hash, emcsim_version, name, scenario_toml, "
                                "created FROM runs ORDER BY created")
        keys = ("scenario_hash", "emcsim_version", "name", "scenario_toml", "created")
        return [dict(zip(keys, row, strict=True)) for row in cur]

    def records(self, scenario_hash: str | None = None,
                cells: Iterable[int] | None = None) -> list[dict[str, Any]]:
        """The stored episodes in key order (of one sweep; of some of its ``cells``).

        Returns
        -------
        list of dict
            Each with ``scenario_hash`` (the base scenario's), ``cell``,
            ``replication``, ``controller``, ``seed``, ``cell_hash``,
            ``emcsim_version``, ``overrides`` (dict) and ``record`` (dict, exactly
            :meth:`~emcsim.sim.result.EpisodeResult.record`).
        """
        out = []
        for h, cell, rep, ctrl, seed, ch, ver, ov, rec in self.raw_records(scenario_hash,
                                                                           cells):
            out.append({"scenario_hash": h, "cell": cell, "replication": rep,
                        "controller": ctrl, "seed": seed, "cell_hash": ch,
                        "emcsim_version": ver, "overrides": json.loads(ov),
                        "record": load_record(rec)})
        return out

    def raw_records(self, scenario_hash: str | None = None,
                    cells: Iterable[int] | None = None) -> Iterable[tuple[Any, ...]]:
        """:meth:`records`'s rows as stored, in key order: ``(scenario_hash, cell,
        replication, controller, seed, cell_hash, emcsim_version, overrides, record)`` with
        ``overrides`` and ``record`` their JSON text (:func:`load_record` reads a record),
        for a reader that decodes each distinct ``overrides`` text once (a sweep has one
        a cell, not one an episode)."""
        sql = ("SELECT scenario_hash, cell, replication, controller, seed, cell_hash, "
               "emcsim_version, overrides, record FROM episodes")
        args: tuple[Any, ...] = ()
        if scenario_hash is not None:
            sql += " WHERE scenario_hash = ?"
            args = (scenario_hash,)
            if cells is not None:
                want = sorted({int(c) for c in cells})
                sql += f" AND cell IN ({', '.join('?' * len(want))})"
                args += tuple(want)
        sql += " ORDER BY scenario_hash, cell, replication, controller"
        return self.conn.execute(sql, args)

    def car_records(self, scenario_hash: str | None = None,
                    cells: Iterable[int] | None = None) -> dict[tuple[str, int, int, str],
                                                                list[dict[str, Any]]]:
        """Every stored car, by episode key ``(scenario_hash, cell, replication,
        controller)``, each episode's cars in car order (:meth:`records`'s filters). An
        episode stored without cars (schema version 1) has no entry."""
        out: dict[tuple[str, int, int, str], list[dict[str, Any]]] = {}
        if not self.has_cars:
            return out
        sql = "SELECT scenario_hash, cell, replication, controller, record FROM cars"
        args: tuple[Any, ...] = ()
        if scenario_hash is not None:
            sql += " WHERE scenario_hash = ?"
            args = (scenario_hash,)
            if cells is not None:
                want = sorted({int(c) for c in cells})
                sql += f" AND cell IN ({', '.join('?' * len(want))})"
                args += tuple(want)
        sql += " ORDER BY scenario_hash, cell, replication, controller, car"
        for h, cell, rep, ctrl, rec in self.conn.execute(sql, args):
            out.setdefault((h, cell, rep, ctrl), []).append(load_record(rec))
        return out

    def integrity_check(self) -> list[str]:
        """SQLite's full ``integrity_check`` (``["ok"]`` when sound)."""
        return [r[0] for r in self.conn.execute("PRAGMA integrity_check")]

    def close(self) -> None:
        """Close the store and release its writer lock (idempotent)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ResultStore({str(self.path)!r})"


def _tables(conn: sqlite3.Connection) -> set[str]:
    return {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def _retry_busy(fn: Callable[[], None], deadline_s: float = 30.0) -> None:
    """Run ``fn``, again after "database is locked" (another process creating the store:
    changing the journal mode does not wait for the busy timeout)."""
    t_end, delay = time.monotonic() + deadline_s, 0.01
    while True:
        try:
            return fn()
        except sqlite3.OperationalError as exc:
            text = str(exc)
            if ("locked" not in text and "busy" not in text) or time.monotonic() > t_end:
                raise
        time.sleep(delay)
        delay = min(0.2, delay * 2)


def _writable(path: Path) -> bool:
    folder = path.absolute().parent
    return os.access(path, os.W_OK) and os.access(folder, os.W_OK | os.X_OK)


def _check_magic(path: Path) -> None:
    """The file starts with SQLite's header (re-read briefly: another process may be
    writing the first page of a new store this very moment)."""
    for attempt in range(6):
        with open(path, "rb") as fh:
            head = fh.read(len(_SQLITE_MAGIC))
        if head == _SQLITE_MAGIC:
            return
        if path.stat().st_size >= 4096 or attempt == 5:
            break
        time.sleep(0.05 * (attempt + 1))
    raise StoreError(f"{path}: not an emcsim result store (not an SQLite database)")


def check_store_path(path: str | os.PathLike[str], *, write: bool) -> bool:
    """Check a store path before anything is opened or created; return whether a store
    file (non-empty) exists there.

    Raises
    ------
    TypeError
        ``path`` is not a ``str`` or path-like.
    StoreError
        An empty path, a directory, anything but a regular file (a device, a FIFO), a
        parent that is a file, or (``write``) a store or a folder this user cannot write
        (SQLite would leave ``-wal``/``-shm`` files behind).
    """
    check_path("store path", path)
    if str(path) == "" or (isinstance(path, str) and not path.strip()):
        raise StoreError(f"{str(path)!r} is empty; allowed: the path of a result store file")
    p = Path(path)
    if p.is_dir():
        raise StoreError(f"{p}: is a directory; allowed: a result store file (created when "
                         "missing)")
    if p.exists() and not p.is_file():  # /dev/null, a FIFO: SQLite would write beside it
        import stat

        mode = p.stat().st_mode
        kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a character device" if stat.S_ISCHR(mode)
                else "a block device" if stat.S_ISBLK(mode) else "a socket"
                if stat.S_ISSOCK(mode) else "not a regular file")
        raise StoreError(f"{p}: is {kind}; allowed: a result store file, or a new file in a "
                         "writable folder")
    exists = p.exists() and p.stat().st_size > 0
    folder = p.absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise StoreError(f"{p}: {folder} is not a directory; allowed: a path whose parents "
                         "are folders")
    if write:
        if p.exists() and not os.access(p, os.W_OK):
            raise StoreError(f"{p}: the store is read-only; allowed: a store this user can "
                             "write (or read it with emcsim export / plot)")
        if not os.access(folder, os.W_OK | os.X_OK):
            what = "the store's folder" if p.exists() else "cannot create the store: its folder"
            raise StoreError(f"{p}: {what} {folder} is read-only (SQLite writes its -wal and "
                             "-shm files beside the store); allowed: a writable folder")
    return exists


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``, or ``ROLLBACK`` on an exception."""

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn

    def __enter__(self) -> sqlite3.Connection:
        self.conn.execute("BEGIN IMMEDIATE")
        return self.conn

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self.conn.execute("COMMIT" if exc_type is None else "ROLLBACK")
