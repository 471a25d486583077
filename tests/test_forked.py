"""Forked worker processes for the report's plots (manipcal.report.forked): the results are those of the
jobs run in order, a job's failure reaches the caller with the worker's traceback, a worker that
dies is an error, and a failure ends the other workers before the caller goes on (nothing of
theirs runs on into a folder the caller removes)."""
import multiprocessing as mp
import os
import time

import pytest

from manipcal.errors import CalibrationError
from manipcal.report.forked import WORKERS_ENV, ForkedJobs, WorkerError, worker_count

pytestmark = pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="no fork on this platform")


def test_results_are_in_job_order_and_jobs_ran_in_workers():
    started = mp.get_context("fork").Event()

    def job(i):
        def run():
            started.set()
            return i * i, os.getpid()
        return run

    with ForkedJobs([job(i) for i in range(7)], 2) as run:
        # the caller's own work: until a worker has taken a job (the caller then helps with the rest)
        assert started.wait(120)
        out = run.results()
    assert [v for v, _ in out] == [i * i for i in range(7)]
    assert {pid for _, pid in out} - {os.getpid()}, "no job ran in a worker"


def test_without_workers_the_jobs_run_here_in_order():
    order = []
    with ForkedJobs([lambda i=i: order.append(i) or os.getpid() for i in range(4)], 0) as run:
        out = run.results()
    assert order == [0, 1, 2, 3] and out == [os.getpid()] * 4


def failing_job_in_worker(started):
    started.set()
    raise ValueError("pose 7 has no measured point")


def test_a_job_failing_in_a_worker_raises_its_exception_with_the_worker_traceback():
    started = mp.get_context("fork").Event()
    with pytest.raises(ValueError, match="pose 7 has no measured point") as info:
        with ForkedJobs([lambda: failing_job_in_worker(started)], 1) as run:
            assert started.wait(120)   # the worker has it (the caller does not run it itself)
            run.results()
    cause = info.value.__cause__
    assert isinstance(cause, WorkerError) and "failing_job_in_worker" in str(cause), cause


def test_a_worker_that_dies_is_an_error():
    started = mp.get_context("fork").Event()

    def die():
        started.set()
        os._exit(3)

    with pytest.raises(WorkerError, match="exited with code 3"):
        with ForkedJobs([die], 1) as run:
            assert started.wait(120)
            run.results()


def test_a_failure_ends_the_other_workers_before_the_caller_goes_on(tmp_path):
    ctx = mp.get_context("fork")
    looping, failing = ctx.Event(), ctx.Event()
    pid_file = tmp_path / "pid"

    def endless():   # a job still drawing when another fails
        pid_file.write_text(str(os.getpid()))
        looping.set()
        while True:
            time.sleep(0.01)

    def fail():
        failing.set()
        assert looping.wait(120)
        raise RuntimeError("a plot failed")

    with pytest.raises(RuntimeError, match="a plot failed"):
        with ForkedJobs([endless, fail], 2) as run:
            assert looping.wait(120) and failing.wait(120)   # both taken by the workers
            run.results()
    with pytest.raises(ProcessLookupError):   # ended and reaped when the block was left
        os.kill(int(pid_file.read_text()), 0)


def test_no_workers_inside_a_daemonic_worker():
    """A run inside a multiprocessing pool's worker (daemonic: it may not start processes) draws
    its plots itself."""
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        assert pool.apply(worker_count) == 0


def test_worker_count_follows_the_environment(monkeypatch):
    monkeypatch.setenv(WORKERS_ENV, "0")
    assert worker_count() == 0
    monkeypatch.setenv(WORKERS_ENV, "3")
    assert worker_count() == 3
    monkeypatch.setenv(WORKERS_ENV, "two")
    with pytest.raises(CalibrationError, match=WORKERS_ENV):
        worker_count()
