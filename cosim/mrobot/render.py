"""Rendering the figures and the video of a run in parallel, with matplotlib imported once.

Matplotlib costs a few tenths of a second to import and each figure a few more to draw, all in
Python. ``RenderPool`` forks one process before the co-simulation, which imports matplotlib
while the master runs; every job handed to it (a function of ``cosim.mrobot.plots`` by name, and its
arguments) is then drawn by a worker forked from that warm process, one worker per CPU, each
drawing its jobs one after another, so the jobs of a run draw on every core and none imports
anything; the first job handed over (the longest, by the callers' convention) at the caller's
priority, the others a little lower. The jobs' arguments go
to the warm process from a thread of the caller's, so handing over a job never waits for
matplotlib's import. ``report()`` says where the time went: the import, and each job's CPU (with
ffmpeg's) and start and end. ``inline`` draws a job in the calling process, for callers without a
pool. The caller of either never imports matplotlib itself.
"""

from __future__ import annotations

import collections
import contextlib
import gc
import multiprocessing
import os
import queue
import resource
import signal
import threading
import time
import traceback
from multiprocessing.connection import wait
from multiprocessing.reduction import ForkingPickler
from pathlib import Path

READY = -1  # the key of the warm process's message that it has imported matplotlib
# The niceness added to every job but the first: callers hand the longest job first (the video),
# which then ends last; when the cores are short, the short jobs, which have time to spare, yield
# to it. Five steps: they still come before other work started with `nice` (ten).
LATER_JOBS_NICE = 5


def _draw(name: str, *args, **kwargs):
    from cosim.mrobot import plots

    return getattr(plots, name)(*args, **kwargs)


class _Done:
    """A job already done, with the interface of the pool's pending jobs."""

    def __init__(self, value):
        self.value = value

    def get(self):
        return self.value


def inline(name: str, *args, **kwargs) -> _Done:
    """Draw one artefact here and now: ``cosim.mrobot.plots.<name>(*args, **kwargs)``."""
    return _Done(_draw(name, *args, **kwargs))


def _cpu_seconds() -> float:
    """CPU time of this process and of the children it waited for (ffmpeg), user + system."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _run_job(out, key: int, name: str, args, kwargs) -> None:
    """In a worker: draw, send (key, (True, value, timing)) or (key, (False, the traceback,
    None)); the timing's CPU is the job's own, with that of the processes it waited for (ffmpeg)."""
    try:
        start, cpu = time.perf_counter(), _cpu_seconds()
        value = _draw(name, *args, **kwargs)
        timing = {"job": name, "start": start, "end": time.perf_counter(), "cpu_s": _cpu_seconds() - cpu}
        out.send((key, (True, value, timing)))
    except BaseException as exc:  # noqa: BLE001 - reported to the caller, who raises it
        out.send((key, (False, "".join(traceback.format_exception(exc)), None)))


def _work(jobs, out) -> None:
    """A worker forked from the warm process: draw the jobs it is sent (ForkingPickler's bytes of
    (key, name, args, kwargs)) one after another until it is sent b"" (or the warm process has
    ended), then end at once. Without
    the cyclic garbage collector: a worker ends within a second, its memory freed whole, and
    draw_m's jobs spent 82 collections, 2 % of their CPU, on garbage that dies with them anyway."""
    gc.disable()
    try:
        while (job := jobs.recv_bytes()) != b"":
            _run_job(out, *ForkingPickler.loads(job))
    except EOFError:  # the warm process has ended: so do we
        pass
    finally:
        os._exit(0)


class _Workers:
    """The warm process's workers, at most ``most``: a job goes to an idle worker, else to a new
    one, else waits for one to be done. A worker draws jobs one after another, so what the first
    job in a process costs (the pages it copies from the warm process, the fonts it opens, the
    interpreter's first runs through matplotlib) is paid once a worker rather than once a job:
    draw_m's five jobs took a tenth less CPU in two workers than in five processes (the same wall
    time on two cores, the longest job handed over first). The first worker (the caller's first,
    longest job) runs at the caller's priority, the others ``LATER_JOBS_NICE`` lower."""

    def __init__(self, most: int, caller):
        self.most, self.caller = most, caller
        self.busy: dict = {}  # result connection -> (worker, key of its job)
        self.idle: list = []  # workers: (pid, job connection, result connection)
        self.waiting: collections.deque = collections.deque()  # (key, job bytes)
        self.forked = 0

    def add(self, key: int, job: bytes) -> None:
        if self.idle:
            self._give(self.idle.pop(), key, job)
        elif len(self.busy) < self.most:
            self._give(self._fork(), key, job)
        else:
            self.waiting.append((key, job))

    def _fork(self):
        job_in, job_out = multiprocessing.Pipe(duplex=False)
        result_in, result_out = multiprocessing.Pipe(duplex=False)
        first = self.forked == 0
        pid = os.fork()
        if pid == 0:
            # only its own ends of its own pipes: a worker holding another's would keep it waiting
            # for jobs after the warm process has ended
            for connection in [self.caller, job_out, result_in, *self._connections()]:
                connection.close()
            if not first:
                os.nice(LATER_JOBS_NICE)
            _work(job_in, result_out)
        self.forked += 1
        job_in.close()
        result_out.close()
        return pid, job_out, result_in

    def _connections(self) -> list:
        return [c for pid, *ends in [w for w, _ in self.busy.values()] + self.idle for c in ends]

    def _give(self, worker, key: int, job: bytes) -> None:
        worker[1].send_bytes(job)
        self.busy[worker[2]] = (worker, key)

    def done(self, ready):
        """(key, result) of the job whose worker's result connection is ``ready``; the worker
        takes the next waiting job, or waits itself."""
        worker, key = self.busy.pop(ready)
        try:
            key, result = ready.recv()
        except EOFError:
            result = (False, f"the process drawing job {key} died", None)
            self._end(worker)
            worker = None
        if worker is not None and self.waiting:
            self._give(worker, *self.waiting.popleft())
        elif worker is not None:
            self.idle.append(worker)
        elif self.waiting:
            self.add(*self.waiting.popleft())
        return key, result

    def _end(self, worker) -> None:
        pid, job_out, result_in = worker
        with contextlib.suppress(OSError):
            job_out.send_bytes(b"")
        job_out.close()
        result_in.close()
        os.waitpid(pid, 0)

    def close(self) -> None:
        """Every idle worker told to end, and waited for."""
        while self.idle:
            self._end(self.idle.pop())

    def kill(self) -> None:
        """Every worker stopped at once, and waited for."""
        for pid, _, _ in [w for w, _ in self.busy.values()] + self.idle:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)


def _serve(jobs, callers_end, warm_up: tuple[str, ...], workers: int) -> None:
    """The warm process: import matplotlib, call the ``warm_up`` functions of cosim.mrobot.plots
    (what every job would otherwise do again, once for all), then hand each job to a worker
    (``_Workers``) and pass its result back, until the caller sends b"" and every job is done,
    or the caller has gone (its end of ``jobs``, inherited as ``callers_end``, closed here so that
    its going ends the pipe)."""
    callers_end.close()
    start = time.perf_counter()
    from cosim.mrobot import plots  # the import every job shares

    imported = time.perf_counter()
    for name in warm_up:
        getattr(plots, name)()
    ready = time.perf_counter()
    jobs.send((READY, (True, {"import_s": imported - start, "warm_up_s": ready - imported, "ready": ready}, None)))
    pool = _Workers(workers, jobs)

    def stop(*_):
        pool.kill()
        os._exit(1)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the caller handles Ctrl-C, then stops us
    more, keys = True, iter(range(1 << 62))  # the caller's keys: 0, 1, ... in the order it sends
    try:
        while more or pool.busy:
            for ready in wait(([jobs] if more else []) + list(pool.busy)):
                if ready is jobs:
                    job = jobs.recv_bytes()
                    if job == b"":
                        more = False
                        continue
                    pool.add(next(keys), job)
                else:
                    jobs.send(pool.done(ready))
    except (EOFError, OSError):  # the caller has gone: nobody wants the drawings
        stop()
    pool.close()


def _cpus() -> int:
    """The CPUs this process may run on (all of them where the system does not say)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class _Pending:
    def __init__(self, pool: RenderPool, key: int):
        self.pool, self.key = pool, key

    def get(self):
        return self.pool.result(self.key)


class RenderPool:
    """Call it like ``inline``; the result's ``get()`` waits for the job. Use it as a context
    manager: on leaving, the warm process is told to finish (stopped at once if the block raised or
    handed over no job).
    ``warm_up``: functions of cosim.mrobot.plots (no arguments) the warm process calls once after
    its import, before any job (``find_encoder`` for a video); ``workers``: the most processes
    drawing at once (default: one per CPU this process may run on)."""

    def __init__(self, warm_up: tuple[str, ...] = (), workers: int | None = None):
        ctx = multiprocessing.get_context("fork")
        self._conn, theirs = ctx.Pipe()
        workers = workers or _cpus()
        self._server = ctx.Process(
            target=_serve, args=(theirs, self._conn, warm_up, workers), daemon=True, name="cosim-render"
        )
        # before the fork: the warm process may be ready (matplotlib already imported) before
        # this process runs again after it
        self._started = time.perf_counter()
        self._server.start()
        theirs.close()
        self._results: dict = {}
        self._timings: list[dict] = []
        self._keys = iter(range(1 << 62))
        self._handed = False  # a job was handed over (else leaving stops the warm process at once)
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()
        self._sender = threading.Thread(target=self._send_all, daemon=True, name="cosim-render-send")
        self._sender.start()

    def __call__(self, name: str, *args, **kwargs) -> _Pending:
        self._handed = True
        key = next(self._keys)
        self._outbox.put(bytes(ForkingPickler.dumps((key, name, args, kwargs))))
        return _Pending(self, key)

    def _send_all(self) -> None:
        """The jobs to the warm process in order, from a thread of their own: a job's arrays fill
        the pipe many times over and the warm process reads them only once matplotlib is imported,
        so the caller goes on meanwhile (the master writes signals.csv)."""
        while (job := self._outbox.get()) is not None:
            try:
                self._conn.send_bytes(job)
            except OSError:  # the warm process has stopped: result() says so
                return
        with contextlib.suppress(OSError):
            self._conn.send_bytes(b"")  # no more jobs

    def result(self, key: int):
        while key not in self._results:
            try:
                k, result = self._conn.recv()
            except EOFError:
                raise RuntimeError("the rendering process stopped before drawing everything") from None
            self._results[k] = result
        ok, value, timing = self._results.pop(key)
        if not ok:
            raise RuntimeError(f"drawing a figure failed:\n{value}")
        self._timings.append(timing)
        return value

    def report(self) -> dict:
        """Where the time went, for the jobs collected so far: the warm process's matplotlib import
        and its warm-up, and per job its CPU time (with ffmpeg's) and when it started and ended, in seconds from
        the pool's start."""
        warm = self._results.get(READY, (None, {"import_s": None, "warm_up_s": None, "ready": None}))[1]
        return {
            "matplotlib_import_s": warm["import_s"],
            "warm_up_s": warm["warm_up_s"],
            "ready_s": None if warm["ready"] is None else warm["ready"] - self._started,
            "jobs": [
                {
                    "job": t["job"],
                    "cpu_s": t["cpu_s"],
                    "start_s": t["start"] - self._started,
                    "end_s": t["end"] - self._started,
                }
                for t in self._timings
            ],
        }

    def __enter__(self) -> RenderPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._outbox.put(None)
        if exc_type is not None or not self._handed:  # nothing (more) to draw: no wait for its import
            self._server.terminate()
        self._sender.join()
        self._server.join()
        self._conn.close()


def collect(jobs) -> list[Path]:
    """The paths the jobs wrote, in order; a job's failure is raised here."""
    return [job.get() for job in jobs]
