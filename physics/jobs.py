"""A progress-reporting parallel map whose pool workers die with their parent.

``run_parallel`` stores each result as it arrives; a job whose worker process dies is
isolated and reported to ``on_error`` without losing the others.  Workers run one BLAS
thread each.
"""

from __future__ import annotations

import os
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, as_completed, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


_LIMITS = []
_USE_PDEATHSIG = True  # tests switch it off to exercise the watchdog alone
_WATCH_SECONDS = 1.0


class WorkerDied(RuntimeError):
    """The worker process running a job died (killed, out of memory, ``os._exit``, a crash
    in native code) before returning its result."""


def _pid_alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped, counts as dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
        return state not in (b"Z", b"X")
    except (OSError, IndexError):
        return True


def _die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process exit when ``parent_pid`` dies, even by SIGKILL: the
    kernel's parent-death signal on Linux, and a watchdog thread everywhere."""
    if _USE_PDEATHSIG and sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    ppid = os.getppid()  # the pool's parent, or a fork server that dies with it
    if not _pid_alive(parent_pid):  # it died before the signal was armed
        os._exit(1)

    def watch():
        import time

        while True:
            time.sleep(_WATCH_SECONDS)
            if os.getppid() != ppid or not _pid_alive(parent_pid):
                os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _single_threaded_worker(parent_pid: int | None = None) -> None:
    if parent_pid is not None:
        _die_with_parent(parent_pid)
    from threadpoolctl import threadpool_limits

    _LIMITS.append(threadpool_limits(limits=1))  # kept referenced: the limit lasts the worker's life


def _restore(saved: dict) -> None:
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@contextmanager
def _single_thread_env():
    # one BLAS thread per worker: the sparse solves oversubscribe the cores otherwise
    # (measured: 2 workers ran slower than 1).  Forked workers get the limit from the
    # initializer; the environment covers platforms that spawn them (at submit).
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        _restore(saved)


def _pool(n: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=n, initializer=_single_threaded_worker, initargs=(os.getpid(),))


def _processes(ex) -> list:
    return list((getattr(ex, "_processes", None) or {}).values())


def _died(procs) -> WorkerDied:
    """The error for a job whose worker died, with the exit codes of the pool's dead
    workers (``procs``, read after the pool was shut down: then they are joined)."""
    import signal

    codes = sorted({p.exitcode for p in procs if getattr(p, "exitcode", None) not in (None, 0)})
    if len(codes) > 1 and -signal.SIGTERM in codes:  # the pool terminates the others once one died
        codes.remove(-signal.SIGTERM)
    names = []
    for c in codes:
        if c < 0:
            try:
                names.append(f"signal {signal.Signals(-c).name}")
            except ValueError:
                names.append(f"signal {-c}")
        else:
            names.append(f"exit code {c}")
    oom = "; SIGKILL is often the out-of-memory killer" if -signal.SIGKILL in codes else ""
    return WorkerDied("the worker process running it died" + (f" ({', '.join(names)}{oom})" if names else ""))


def run_parallel(fn: Callable, jobs: Iterable[tuple], on_result: Callable, executor: Executor | None = None,
                 workers: int | None = None, progress: bool = True, desc: str = "", total: int | None = None,
                 done: int = 0, on_error: Callable | None = None, prepare: Callable | None = None) -> None:
    """Run ``fn(*job)`` for every job on ``executor`` (default: a local process pool of
    ``workers``) and call ``on_result(job, result)`` in this process as each one finishes,
    with a progress bar over ``total`` (``done`` of them finished before).

    A job that raises, or whose worker process dies, is passed to ``on_error(job, exc)``
    (``exc`` a :class:`WorkerDied` for a dead worker) and the other jobs go on; without
    ``on_error`` the first such error is raised once every other job is done and stored.
    On the local pool a dead worker breaks the pool: the jobs that were running with it
    are rerun each in a worker of its own, so only the job that kills its worker is
    reported.  The local pool's workers exit when this process dies (even by SIGKILL).

    ``prepare(job)``, if given, makes the arguments of a job in this process just before it
    is submitted (e.g. a warm start from the jobs finished so far); ``on_result`` and
    ``on_error`` still get the job itself.  With it, an ``executor`` too gets at most
    ``workers`` (default: the CPU count) jobs at a time, so later jobs see earlier results."""
    jobs = list(jobs)
    args = prepare or (lambda job: job)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total if total is not None else len(jobs), initial=done, desc=desc, unit="job")
    errors = []

    def fail(job, exc):
        if on_error is not None:
            on_error(job, exc)
        else:
            errors.append(exc)
        if bar is not None:
            bar.update(1)

    def ok(job, res):
        on_result(job, res)
        if bar is not None:
            bar.update(1)

    try:
        if executor is not None:
            limit = (workers or os.cpu_count() or 1) if prepare is not None else len(jobs)
            pending = deque(jobs)
            futs: dict = {}
            try:
                while pending or futs:
                    while pending and len(futs) < limit:
                        job = pending.popleft()
                        futs[executor.submit(fn, *args(job))] = job
                    finished, _ = wait(futs, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        job = futs.pop(fut)
                        try:
                            res = fut.result()
                        except Exception as exc:  # noqa: BLE001 - reported, the others go on
                            fail(job, exc)
                            continue
                        ok(job, res)
            finally:
                for fut in futs:
                    fut.cancel()
        elif jobs:
            _run_local(fn, jobs, workers or min(len(jobs), os.cpu_count() or 1), ok, fail, args)
    finally:
        if bar is not None:
            bar.close()
    if errors:
        raise errors[0]


def _settle(fut, job, ok, fail) -> bool:
    """Hand a finished future's result to ``ok`` or its exception to ``fail``; False when
    its worker died (the pool broke: which job killed it is not known yet)."""
    try:
        res = fut.result()
    except BrokenProcessPool:
        return False
    except Exception as exc:  # noqa: BLE001 - any job error is the job's result
        fail(job, exc)
        return True
    ok(job, res)
    return True


def _run_local(fn, jobs, n, ok, fail, args=lambda job: job) -> None:
    """The local pool: at most ``n`` jobs in flight, so that when a worker dies the jobs
    that may have died with it (those in flight) are known; each of those is rerun alone in
    a one-worker pool, which tells the job that kills its worker from the bystanders."""
    n = max(1, min(n, len(jobs)))
    pending = deque(range(len(jobs)))
    suspects: list[int] = []
    while pending:
        ex = _pool(n)
        inflight: dict = {}
        broken = []
        try:
            while pending or inflight:
                while pending and not broken and len(inflight) < n:
                    i = pending.popleft()
                    with _single_thread_env():
                        inflight[ex.submit(fn, *args(jobs[i]))] = i
                if not inflight:
                    break
                finished, _ = wait(inflight, return_when=FIRST_COMPLETED)
                for fut in finished:
                    i = inflight.pop(fut)
                    if not _settle(fut, jobs[i], ok, fail):
                        broken.append(i)
        finally:
            procs = _processes(ex)
            ex.shutdown(wait=True, cancel_futures=True)
        if len(broken) == 1:  # it was alone in flight: it is the one
            fail(jobs[broken[0]], _died(procs))
        else:
            suspects += broken
    # each suspect alone in its own worker (up to n at a time)
    while suspects:
        batch, suspects = suspects[:n], suspects[n:]
        pools, dead = {}, []
        try:
            for i in batch:
                ex = _pool(1)
                with _single_thread_env():
                    fut = ex.submit(fn, *args(jobs[i]))
                pools[fut] = (i, ex, _processes(ex))
            for fut in as_completed(pools):
                if not _settle(fut, jobs[pools[fut][0]], ok, fail):
                    dead.append(fut)
        finally:
            for _, ex, _ in pools.values():
                ex.shutdown(wait=True, cancel_futures=True)
        for fut in dead:
            i, _, procs = pools[fut]
            fail(jobs[i], _died(procs))
