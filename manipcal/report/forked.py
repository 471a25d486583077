"""Independent jobs of a run in forked worker processes (the report's plots).

The report's plots are independent of each other and of the learning curve's refits: on two cores,
two worker processes draw them while the calling process goes on with its own work. A worker is a
``fork`` of the caller, so the jobs (closures over the fitted models and the poses) are not
pickled; only what each job returns comes back, through a pipe.

* The workers take the next job to do from a shared counter (the slow ones first when listed
  first: they end together), and so does the caller once its own work is done and it asks for the
  results. The workers run at a lower priority (:data:`WORKER_NICE`): the caller's own work
  keeps its core on a shared machine.
* A job that raises stops the set: the caller gets the job's exception (caused by a
  :class:`WorkerError` holding the job's traceback in the worker), the other workers are
  ended, nothing runs on after :class:`ForkedJobs` exits.
  A worker that dies without an exception (killed, out of memory) is an error too.
* What the jobs write goes where the caller asked, file by file atomically
  (:mod:`manipcal.io.files`); the caller's ``output_folder`` folder is moved into place only after every
  worker has exited, or removed after they were ended.
* Without ``fork`` (not Linux or macOS), with one CPU, in a daemonic process (a
  ``multiprocessing`` pool's worker) or with ``MANIPCAL_PLOT_WORKERS=0`` the jobs run in the
  calling process, one after the other, with the same results.

The caller's threads do not follow it into a fork: the jobs use none of them (the BLAS pool,
which OpenBLAS restarts after a fork, runs one thread under ``run_calibrate``; OpenMP, which the
diagnosis's k-means uses, is not used by the plots). Python 3.12 and later warn
(``DeprecationWarning``) on a fork of a process that has threads, which numpy's BLAS pool makes.
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import traceback
import weakref
from multiprocessing.connection import wait

from ..errors import CalibrationError

__all__ = ["ForkedJobs", "WorkerError", "logged_job", "relog", "worker_count", "WORKERS_ENV"]

#: Environment variable: the number of worker processes (0: every job in the calling process).
WORKERS_ENV = "MANIPCAL_PLOT_WORKERS"


class WorkerError(RuntimeError):
    """A worker process failed: it died, or (as the cause of a job's exception) the job's
    traceback in it."""


def worker_count(default_max: int = 2) -> int:
    """Worker processes for the plots: ``$MANIPCAL_PLOT_WORKERS`` when set, else one per CPU this
    process may run on, at most ``default_max``; 0 when ``fork`` is not available, there is one
    CPU (nothing to run beside the caller), or this process is itself a daemonic worker (of a
    ``multiprocessing`` pool, or of :class:`ForkedJobs`: it may not start processes).

    Raises
    ------
    CalibrationError
        ``$MANIPCAL_PLOT_WORKERS`` is not a non-negative integer.
    """
    if "fork" not in mp.get_all_start_methods() or mp.current_process().daemon:
        return 0
    text = os.environ.get(WORKERS_ENV, "").strip()
    if text:
        if not text.isdigit():
            raise CalibrationError(f"environment variable {WORKERS_ENV}={text!r}: expected the number of plot "
                                   "worker processes, an integer >= 0 (0: every plot in this process)")
        return int(text)
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:       # macOS
        cpus = os.cpu_count() or 1
    return 0 if cpus < 2 else min(cpus, default_max)


#: Niceness added to a worker: the caller's own work (the learning curve's refits), which the
#: run waits for, keeps a core when other jobs share the machine; on an idle one it changes nothing.
WORKER_NICE = 5


def _take(counter, n: int) -> int | None:
    """The index of the next job nobody has taken, or None."""
    with counter.get_lock():
        i = counter.value
        counter.value += 1
    return i if i < n else None


def _work(jobs, counter, conn) -> None:
    """A worker: run the next job until none is left, sending ``("ok", i, result)`` for each, or
    ``("error", i, exception, traceback text)`` and stop; ``("done",)`` at the end."""
    try:
        try:
            os.nice(WORKER_NICE)
        except OSError:          # pragma: no cover - not allowed: it only orders the processes
            pass
        while True:
            i = _take(counter, len(jobs))
            if i is None:
                break
            try:
                conn.send(("ok", i, jobs[i]()))
            except BaseException as exc:   # noqa: BLE001  (sent to the caller, which raises it)
                tb = traceback.format_exc()
                try:
                    conn.send(("error", i, exc, tb))
                except Exception:          # an exception that does not pickle: its text
                    conn.send(("error", i, RuntimeError(f"{type(exc).__name__}: {exc}"), tb))
                return
        conn.send(("done",))
    finally:
        conn.close()


class ForkedJobs:
    """Run ``jobs`` (callables without arguments, results picklable) in ``workers`` forked
    processes while the caller goes on; :meth:`results` waits for them.

    Use as a context manager: the workers start on entry, and on exit any still running are
    ended (a failure in the caller's own work, an interrupt) and every worker is joined::

        with ForkedJobs(jobs, worker_count()) as run:
            mine = own_work()
            theirs = run.results()

    With ``workers`` 0 the jobs run in :meth:`results`, in the calling process, in order.
    """

    def __init__(self, jobs, workers: int):
        self.jobs = list(jobs)
        self.workers = max(0, min(int(workers), len(self.jobs)))
        self._procs = []
        self._conns = []
        self._collected = False
        self._finalizer = None
        self._counter = None

    def __enter__(self) -> "ForkedJobs":
        return self.start()

    def start(self) -> "ForkedJobs":
        """Start the workers (the jobs run from now on); :meth:`close` or the ``with`` block ends them."""
        if self.workers and not self._procs:
            ctx = mp.get_context("fork")
            counter = self._counter = ctx.Value("i", 0)
            for _ in range(self.workers):
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_work, args=(self.jobs, counter, send), daemon=True)
                proc.start()
                send.close()                # the worker's end: EOF here once it exits
                self._procs.append(proc)
                self._conns.append(recv)
            # dropped unfinished (the caller failed before asking for the results): ended then
            self._finalizer = weakref.finalize(self, _end, list(self._procs), list(self._conns), True)
        return self

    def results(self) -> list:
        """Every job's result, in the order of ``jobs``; the jobs no worker has taken yet are run
        here meanwhile.

        Raises
        ------
        BaseException
            The first exception a job raised (its worker's traceback in the message).
        WorkerError
            A worker exited without finishing its jobs (killed, out of memory); as the cause of a
            job's exception, that job's traceback in the worker.
        """
        self._collected = True
        if not self._procs:
            return [job() for job in self.jobs]
        out, got = [None] * len(self.jobs), set()
        while (i := _take(self._counter, len(self.jobs))) is not None:   # this process helps
            out[i] = self.jobs[i]()
            got.add(i)
        pending = dict(zip(self._conns, self._procs))
        proc_of = dict(pending)
        finished = set()
        while pending:
            for conn in wait(list(pending)):
                try:
                    msg = conn.recv()
                except EOFError:
                    proc = pending.pop(conn)
                    proc.join()
                    if conn not in finished:
                        raise WorkerError(f"worker process {proc.pid} exited with code {proc.exitcode} before "
                                          "finishing its jobs (killed? out of memory?)") from None
                    continue
                if msg[0] == "ok":
                    out[msg[1]] = msg[2]
                    got.add(msg[1])
                elif msg[0] == "done":
                    finished.add(conn)
                else:
                    _, i, exc, tb = msg
                    raise exc from WorkerError(f"job {i} of {len(self.jobs)}, in worker process {proc_of[conn].pid}:"
                                               f"\n{tb}")
        if len(got) != len(self.jobs):   # pragma: no cover - every worker said done
            raise WorkerError(f"jobs {sorted(set(range(len(self.jobs))) - got)} were not run")
        return out

    def __exit__(self, *exc_info) -> None:
        # a failure, or results never asked for (a worker could block on a full pipe): ended
        self.close(terminate=exc_info[0] is not None or not self._collected)

    def close(self, terminate: bool = True) -> None:
        """End the workers still running (``terminate``) or wait for them, and join them all."""
        if self._finalizer is not None:
            self._finalizer.detach()
            self._finalizer = None
        _end(self._procs, self._conns, terminate)


def _end(procs, conns, terminate: bool) -> None:
    for proc in procs:
        if terminate and proc.is_alive():
            proc.terminate()
    for proc in procs:
        proc.join()
    for conn in conns:
        conn.close()


class _Collect(logging.Handler):
    """Keeps the records of one job as ``(logger name, level, message)``: plain values, so a forked
    worker can send them back."""

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.records = []

    def emit(self, record):
        self.records.append((record.name, record.levelno, record.getMessage()))


def logged_job(fn, *args, **kw):
    """A job for :class:`ForkedJobs`: ``fn(*args, **kw)``, returning its value and what it logged on
    the ``manipcal`` loggers (kept from the handlers while it runs), for :func:`relog` to log again
    in job order: the log then reads as if the jobs had run one after the other."""
    def job():
        top = logging.getLogger("manipcal")
        keep = _Collect()
        handlers, propagate = top.handlers[:], top.propagate
        top.handlers, top.propagate = [keep], False
        try:
            return fn(*args, **kw), keep.records
        finally:
            top.handlers, top.propagate = handlers, propagate
    return job


def relog(job_result):
    """The value of a :func:`logged_job` result, after logging again what the job logged."""
    value, records = job_result
    for name, level, msg in records:
        logging.getLogger(name).log(level, msg)
    return value
