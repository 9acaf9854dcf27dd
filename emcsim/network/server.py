"""An edge server's processor: anytime agent requests over M/M/1 background load.

Model (paper, Secs. II-B1 and IV-E)
-----------------------------------
Each edge server has one processor. It is shared by two kinds of work:

* **Background jobs** -- the server's other customers. They form an M/M/1
  stream: Poisson arrivals at rate ``lam`` (1/s), exponential work with rate
  ``mu`` (1/s), so with ``rho = lam / mu < 1`` the sojourn time of a job under
  FIFO is exp(``mu - lam``). :meth:`EdgeServer.add_job` adds one ordinary
  (background-class) job with given work, e.g. for tests.
* **Agent requests** (:meth:`EdgeServer.submit`), of two kinds
  (:mod:`emcsim.network.requests` decides which):

  - *anytime* computations: a request entered at ``env.now`` takes whatever processor
    time it is given until ``deadline_send``, the instant the server must send its reply,
    or until it has received its sample budget's ``work``; its event succeeds then with
    the processor time (s) received, which the caller turns into a sample count
    ``n = floor(c * processor_time / T)``;
  - *M/M/1 customers* (``deadline_send = inf``): a request with its own service ``work``
    that leaves when it has received it; its event succeeds at its departure.

  Several requests may be present at once.

Disciplines
-----------
A discipline is a small object whose :meth:`rates` method maps the jobs present
(in arrival order) to the processor shares they get until the next event:

* :class:`FIFO` -- non-preemptive first come, first served. A request waits
  behind the jobs that arrived before it, then holds the processor until its
  deadline; later background jobs wait behind it.
* :class:`ProcessorSharing` -- all jobs present share the processor equally.
  A request receives the integral of its share; a background job leaves when
  the integral of its share reaches its work. The mean sojourn of M/M/1-PS is
  ``1 / (mu - lam)`` too (its distribution is not exponential).
* :class:`Priority` -- preemptive-resume priority of agent requests over
  background work (URLLC prioritisation in 5G). A background job in service is
  preempted and later resumes its remaining work; requests among themselves and
  background jobs among themselves are served FIFO.

The processor is one SimPy process running an exact *next-event* loop: shares
are constant between events, so it sleeps until the earliest of the next
completion (remaining work / share) and the next request deadline; an arrival
interrupts it (:class:`simpy.Interrupt`), and it then credits every job with
``share * elapsed`` and re-plans. There is no time stepping.

Stationary start
----------------
The background stream starts lazily (:meth:`EdgeServer.start_background`, or
the first :meth:`~EdgeServer.submit` / :meth:`~EdgeServer.add_job`), so an idle
server that no agent reaches costs nothing. With ``start="stationary"`` and
``lam < mu`` the queue starts in the exact M/M/1 stationary state: the number in
system is geometric, ``P(n) = (1 - rho) rho**n``, and every job's remaining work
is exp(``mu``) by memorylessness. This is exact for FIFO and for PS (the number
in system is the same birth-death chain, and residual works are memoryless).
For Priority it is the state of the background-only queue, hence exact when
the background starts no later than the first agent request (as the lazy start
does); agent traffic then moves the queue away from it. Jobs present at the
start have unknown arrival times: they count in ``background_completed`` but give
no sojourn time, so recorded sojourns need no warm-up discarded. With
``lam >= mu`` (unstable) the queue starts empty.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import simpy

__all__ = ["DISCIPLINES", "FIFO", "Discipline", "EdgeServer", "Job", "Priority", "ProcessorSharing"]

_REL_TOL = 1e-12


def _tol(t: float) -> float:
    """Return the time tolerance at time ``t`` (a few ulps of ``t``)."""
    return _REL_TOL * max(1.0, abs(t))


@dataclass(eq=False, slots=True)
class Job:
    """A job present at the processor (hashable by identity).

    ``agent`` tells a request from a background job; ``arrival`` is NaN for a
    job present at the stationary start; ``remaining`` (s of processor time) is
    ``inf`` for a request, ``deadline`` (``deadline_send``) is ``inf`` for a
    background job; ``done`` (None for stream jobs) succeeds when it leaves;
    ``received`` is the processor time received so far (s); ``customer`` marks an M/M/1
    customer whose sojourn is recorded (one with a deadline reneges at it).
    """

    agent: bool
    arrival: float
    remaining: float
    deadline: float
    done: simpy.Event | None
    received: float = 0.0
    value: Any = None
    customer: bool = False


class Discipline(Protocol):
    """Service discipline: the processor shares of the jobs present."""

    name: str

    def rates(self, jobs: Sequence[Job]) -> dict[Job, float]:
        """Return the share (0..1] of each served job; ``jobs`` in arrival order."""
        ...


class FIFO:
    """Non-preemptive first come, first served: the oldest job holds the processor."""

    name = "fifo"

    def rates(self, jobs: Sequence[Job]) -> dict[Job, float]:
        """Give the whole processor to the oldest job present."""
        return {jobs[0]: 1.0} if jobs else {}


class ProcessorSharing:
    """Egalitarian processor sharing: each of the ``n`` jobs present gets ``1/n``."""

    name = "ps"

    def rates(self, jobs: Sequence[Job]) -> dict[Job, float]:
        """Share the processor equally among all jobs present."""
        if not jobs:
            return {}
        share = 1.0 / len(jobs)
        return dict.fromkeys(jobs, share)


class Priority:
    """Preemptive-resume priority of agent requests over background jobs (FIFO within)."""

    name = "priority"

    def rates(self, jobs: Sequence[Job]) -> dict[Job, float]:
        """Serve the oldest agent request, else the oldest background job."""
        for job in jobs:
            if job.agent:
                return {job: 1.0}
        return {jobs[0]: 1.0} if jobs else {}


DISCIPLINES: dict[str, type] = {"fifo": FIFO, "ps": ProcessorSharing, "priority": Priority}


class EdgeServer:
    """One edge server's processor, shared by agent requests and background jobs.

    Parameters
    ----------
    env : simpy.Environment
        The simulation environment (the processor runs in it as a process).
    discipline : Discipline, Discipline class or str
        Service discipline: an object with ``rates``, a class to instantiate,
        or a key of :data:`DISCIPLINES` (``"fifo"``, ``"ps"``, ``"priority"``).
    lam : float
        Background arrival rate (1/s), ``>= 0``; 0 means no background load.
    mu : float
        Background service rate (1/s), ``> 0``: job work is exp(``mu``).
    rng : numpy.random.Generator, optional
        Source of the background stream; required when ``lam > 0``.
    start : {"stationary", "empty"}
        Initial background state when the stream starts (see module docstring).

    Attributes
    ----------
    background_completed : int
        Background jobs completed (including :meth:`add_job` jobs).
    agent_served : int
        Agent requests whose deadline has passed (reply sent).
    agent_zero : int
        Agent requests that received no processor time.
    agent_times : list of float
        Processor time of each served agent request, in order of service.
    agent_sojourns : list of float
        Sojourn (s) of every agent request that was an M/M/1 customer, in departure order.
    """

    def __init__(
        self,
        env: simpy.Environment,
        *,
        discipline: Discipline | type | str,
        lam: float = 0.0,
        mu: float = 1.0,
        rng: np.random.Generator | None = None,
        start: str = "stationary",
    ) -> None:
        if not (math.isfinite(lam) and lam >= 0.0):
            raise ValueError(f"lam: {lam} must be finite and >= 0")
        if not (math.isfinite(mu) and mu > 0.0):
            raise ValueError(f"mu: {mu} must be finite and > 0")
        if start not in ("stationary", "empty"):
            raise ValueError(f"start: {start!r} is neither 'stationary' nor 'empty'")
        if lam > 0.0 and rng is None:
            raise ValueError("rng: a numpy Generator is required when lam > 0")
        if isinstance(discipline, str):
            discipline = DISCIPLINES[discipline.lower()]
        self.discipline: Discipline = discipline() if isinstance(discipline, type) else discipline
        self.env = env
        self.lam = float(lam)
        self.mu = float(mu)
        self.rng = rng
        self.start = start
        self.background_completed = 0
        self.agent_served = 0
        self.agent_zero = 0
        self.agent_times: list[float] = []
        self.agent_sojourns: list[float] = []
        self._sojourns: list[float] = []
        self._jobs: list[Job] = []
        self._n_agents = 0
        self._rates: dict[Job, float] = {}
        self._due: list[Job] = []
        self._last = env.now
        self._proc: simpy.Process | None = None
        self._sleeping = False
        self._wake_pending = False
        self._started = False

    @property
    def sojourn_times(self) -> np.ndarray:
        """Sojourn times (s) of completed background jobs, in completion order."""
        return np.asarray(self._sojourns, dtype=np.float64)

    @property
    def n_in_system(self) -> int:
        """Number of jobs (requests and background) present now."""
        return len(self._jobs)

    def start_background(self, at: float | None = None) -> None:
        """Start the background stream (once; later calls do nothing).

        Parameters
        ----------
        at : float, optional
            Start time, ``>= env.now``; default ``env.now``. At that time the
            queue is filled with its stationary state (``start="stationary"``,
            ``lam < mu``) and Poisson arrivals begin.
        """
        if self._started:
            return
        now = self.env.now
        at = now if at is None else float(at)
        if not at >= now:
            raise ValueError(f"at: {at} is before env.now = {now}")
        self._started = True
        if self.lam == 0.0:
            return
        if at == now:
            self._fill_stationary()
        self.env.process(self._background(at - now))

    def submit(self, deadline_send: float = math.inf, work: float = math.inf,
               value: Any = None, customer: bool = False) -> simpy.Event:
        """Enter an agent request now.

        An anytime request (finite ``deadline_send``) takes whatever processor time it is
        given until its send time, or until it has received ``work`` s (its sample budget),
        whichever comes first. An M/M/1 customer (``deadline_send = inf``, finite ``work``)
        leaves when its service ``work`` is done.

        Parameters
        ----------
        deadline_send : float
            Time (s) at which the server sends its reply, ``>= env.now``.
        work : float
            Processor time (s) after which the request is done; ``inf`` by default.
        value : callable, optional
            Maps the processor time received to the event's value (default: itself).
        customer : bool
            An M/M/1 customer (its sojourn is recorded in :attr:`agent_sojourns`); with a
            finite ``deadline_send`` it reneges then if its ``work`` is not done
            (``network.late_requests = "drop"``). A customer with an infinite deadline is one
            whatever this says.

        Returns
        -------
        simpy.Event
            Succeeds when the request leaves (at ``deadline_send`` or when its work is
            done) with the processor time (s) it received (or ``value`` of it).
        """
        now = self.env.now
        if not deadline_send >= now:
            raise ValueError(f"deadline_send: {deadline_send} is before env.now = {now}")
        if not work > 0.0:
            raise ValueError(f"work: {work} must be > 0")
        if deadline_send == math.inf and work == math.inf:
            raise ValueError("deadline_send, work: one of them must be finite")
        self.start_background()
        done = self.env.event()
        job = Job(True, now, float(work), float(deadline_send), done)
        job.value = value
        job.customer = customer or deadline_send == math.inf
        self._arrive(job)
        return done

    def add_job(self, work_s: float) -> simpy.Event:
        """Enter a background-class job of ``work_s`` s of work now.

        The returned event succeeds when the job completes, with its sojourn time (s).
        """
        if not (math.isfinite(work_s) and work_s >= 0.0):
            raise ValueError(f"work_s: {work_s} must be finite and >= 0")
        self.start_background()
        done = self.env.event()
        self._arrive(Job(False, self.env.now, float(work_s), math.inf, done))
        return done

    def _fill_stationary(self) -> None:
        """Put the M/M/1 stationary number of jobs, each with exp(mu) work, in the queue."""
        if self.start != "stationary" or self.lam >= self.mu:
            return
        assert self.rng is not None
        n = int(self.rng.geometric(1.0 - self.lam / self.mu)) - 1
        for work in self.rng.exponential(1.0 / self.mu, size=n):
            self._arrive(Job(False, math.nan, float(work), math.inf, None))

    def _background(self, delay: float) -> Generator[simpy.Event, Any, None]:
        """Poisson arrivals at rate lam with exp(mu) work (after ``delay``)."""
        env, rng = self.env, self.rng
        assert rng is not None
        if delay > 0.0:
            yield env.timeout(delay)
            self._fill_stationary()
        mean_gap, mean_work = 1.0 / self.lam, 1.0 / self.mu
        while True:
            yield env.timeout(rng.exponential(mean_gap))
            self._arrive(Job(False, env.now, float(rng.exponential(mean_work)), math.inf, None))

    def _arrive(self, job: Job) -> None:
        """Add a job and wake the processor so that it re-plans."""
        self._jobs.append(job)
        self._n_agents += job.agent
        if self._proc is None:
            self._last = self.env.now
            self._proc = self.env.process(self._processor())
        elif self._sleeping and not self._wake_pending:
            self._wake_pending = True
            self._proc.interrupt("arrival")

    def _processor(self) -> Generator[simpy.Event, Any, None]:
        """The next-event loop: plan, sleep until the next event or an arrival, credit."""
        env = self.env
        while True:
            delay = self._plan()
            self._sleeping = True
            timed_out = False
            try:
                yield env.event() if delay is None else env.timeout(delay)
                timed_out = True
            except simpy.Interrupt:
                pass
            self._sleeping = False
            self._wake_pending = False
            self._advance()
            self._retire(self._due if timed_out else ())

    def _plan(self) -> float | None:
        """Fix the shares until the next event; return the delay to it (None: idle)."""
        now = self.env.now
        self._rates = self.discipline.rates(self._jobs) if self._jobs else {}
        cand = [(job.remaining / r, job) for job, r in self._rates.items() if r > 0.0]
        if self._n_agents:
            cand += [(job.deadline - now, job) for job in self._jobs if job.agent]
        if not cand:
            self._due = []
            return None
        best = max(min(d for d, _ in cand), 0.0)
        tie = best + _tol(now)
        self._due = [job for d, job in cand if d <= tie]
        return best

    def _advance(self) -> None:
        """Credit each served job with ``share * elapsed`` since the last event."""
        now = self.env.now
        dt = now - self._last
        if dt > 0.0:
            for job, r in self._rates.items():
                work = r * dt
                job.received += work
                job.remaining -= work
        self._last = now

    def _retire(self, due: Sequence[Job]) -> None:
        """Remove finished jobs: ``due`` ones, served ones out of work, expired requests."""
        now, forced, served = self.env.now, set(due), self._rates
        tol = _tol(now)
        keep: list[Job] = []
        gone: list[Job] = []
        for job in self._jobs:
            out = job.deadline - now <= tol or (job in served and job.remaining <= tol)
            (gone if out or job in forced else keep).append(job)
        if gone:
            self._jobs = keep
            for job in gone:
                self._finish(job, now)

    def _finish(self, job: Job, now: float) -> None:
        """Record a departing job and succeed its event."""
        if job.agent:
            self._n_agents -= 1
            t = min(max(job.received, 0.0), job.deadline - job.arrival)
            self.agent_served += 1
            self.agent_zero += t == 0.0
            self.agent_times.append(t)
            if job.customer:
                self.agent_sojourns.append(now - job.arrival)
            if job.done is not None:
                job.done.succeed(t if job.value is None else job.value(t))
            return
        self.background_completed += 1
        sojourn = now - job.arrival
        if not math.isnan(sojourn):
            self._sojourns.append(sojourn)
        if job.done is not None:
            job.done.succeed(sojourn)
