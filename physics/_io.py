"""Small shared helpers: atomic file writes, a per-folder writer lock and a
progress-reporting parallel map whose pool workers die with their parent.

``atomic_target`` writes to a temporary name unique to the writer (``.<stem>.<pid>.<random>.tmp<suffix>``
in the same folder) and renames it onto the target, so a reader never sees a half-written
file and two writers never share a temporary file.  ``folder_lock`` is an exclusive
``flock`` on a lock file: the kernel drops it when the holder dies, so a stale lock never
blocks the next run.  ``run_parallel`` stores each result as it arrives; a job whose worker
process dies is isolated and reported to ``on_error`` without losing the others.
"""

from __future__ import annotations

import json
import os
import re
import sys
import threading
import uuid
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, as_completed, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path

# the temporary files of atomic_target: ".<stem>.<pid>.<32 hex>.tmp<suffix>"
TEMP_NAME = re.compile(r"^\..*\.\d+\.[0-9a-f]{32}\.tmp(\.[^.]*)?$")


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_target(path):
    """Yield a temporary path beside ``path``, unique to this writer (pid and a random
    part); on success flush it to disk and rename it onto ``path``, so a reader (or a
    resumed run) never sees a half-written file.  On an exception (a full disk, a kill
    signal turned into an exception) the temporary file is removed and ``path`` is left
    as it was."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex}.tmp{path.suffix}")
    try:
        yield tmp
        try:
            fd = os.open(tmp, os.O_RDONLY)
        except FileNotFoundError:
            raise FileNotFoundError(f"{tmp}: the writer produced no file") from None
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    finally:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass


class DuplicateKeyError(ValueError):
    """A JSON object that names a key twice (``json`` would silently keep the last)."""


def json_loads_unique(text: str):
    """``json.loads`` that refuses a key given twice in one object (DuplicateKeyError)."""
    def hook(pairs):
        out = {}
        for key, value in pairs:
            if key in out:
                raise DuplicateKeyError(f"key {key!r} appears twice in one object (a duplicate key: JSON keeps "
                                        f"only the last)")
            out[key] = value
        return out

    return json.loads(text, object_pairs_hook=hook)


def atomic_write_text(path, text: str) -> None:
    with atomic_target(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def remove_stale_temps(folder) -> list[Path]:
    """Remove the temporary files of :func:`atomic_target` left in ``folder`` by writers
    that died (call it only while holding the folder's lock).  Returns the removed paths."""
    removed = []
    for p in Path(folder).iterdir():
        if TEMP_NAME.match(p.name) and p.is_file():
            try:
                p.unlink()
                removed.append(p)
            except FileNotFoundError:
                pass
    return removed


def save_figure(fig, path) -> None:
    """``fig.savefig`` atomically (format from the suffix: PNG, PDF, ...)."""
    with atomic_target(path) as tmp:
        fig.savefig(tmp, dpi=130)


# ---------------------------------------------------------------------------------------
# one writer per folder


class FolderLockedError(ValueError):
    """Another process (or thread) is writing this folder."""


_HELD: dict[str, tuple[int, int, list]] = {}  # folder -> (fd, owning thread id, [depth])
_HELD_GUARD = threading.Lock()


def _forget_locks_in_child() -> None:
    # a forked child (a pool worker) must not keep the parent's lock alive once the parent
    # is gone: close its copies of the lock files (the parent's lock is unaffected)
    for fd, _, _ in _HELD.values():
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_locks_in_child)


@contextmanager
def folder_lock(folder, lock_name: str = ".lock", label=None, what: str = "this folder",
                error: type = FolderLockedError):
    """Hold an exclusive lock on ``folder`` (the file ``folder/lock_name``) for the block.

    A second process (or another thread of this one) gets ``error`` (a
    :class:`FolderLockedError`) naming ``label`` (default: the folder) and the holder's pid
    at once, instead of waiting.  Re-entrant within one thread.  The lock is an ``flock``:
    it goes away with the process that holds it (even after ``kill -9``), so a leftover
    lock file never blocks a later run.  Where ``fcntl`` is missing (Windows) the block
    runs unlocked."""
    folder = Path(folder)
    label = folder if label is None else label
    key = str(folder.resolve())
    me = threading.get_ident()
    with _HELD_GUARD:
        held = _HELD.get(key)
        if held is not None:
            if held[1] != me:
                raise error(f"{label}: {what} is being written by another thread of this process "
                            f"(pid {os.getpid()}); one writer at a time")
            held[2][0] += 1
    if held is not None:
        try:
            yield
        finally:
            held[2][0] -= 1
        return
    try:
        import fcntl
    except ImportError:  # no advisory locks here
        yield
        return
    path = folder / lock_name
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
        except OSError:
            holder = "unknown"
        os.close(fd)
        raise error(f"{label}: {what} is being written by another process (pid {holder}, lock {path}); "
                    "wait for it to finish or use another folder") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except OSError:
        pass
    with _HELD_GUARD:
        _HELD[key] = (fd, me, [1])
    try:
        yield
    finally:
        with _HELD_GUARD:
            _HELD.pop(key, None)
        os.close(fd)  # releases the flock


# ---------------------------------------------------------------------------------------
# parallel map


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
                 done: int = 0, on_error: Callable | None = None) -> None:
    """Run ``fn(*job)`` for every job on ``executor`` (default: a local process pool of
    ``workers``) and call ``on_result(job, result)`` in this process as each one finishes,
    with a progress bar over ``total`` (``done`` of them finished before).

    A job that raises, or whose worker process dies, is passed to ``on_error(job, exc)``
    (``exc`` a :class:`WorkerDied` for a dead worker) and the other jobs go on; without
    ``on_error`` the first such error is raised once every other job is done and stored.
    On the local pool a dead worker breaks the pool: the jobs that were running with it
    are rerun each in a worker of its own, so only the job that kills its worker is
    reported.  The local pool's workers exit when this process dies (even by SIGKILL)."""
    jobs = list(jobs)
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
            futs = {executor.submit(fn, *job): job for job in jobs}
            try:
                for fut in as_completed(futs):
                    try:
                        res = fut.result()
                    except Exception as exc:  # noqa: BLE001 - reported, the others go on
                        fail(futs[fut], exc)
                        continue
                    ok(futs[fut], res)
            finally:
                for fut in futs:
                    fut.cancel()
        elif jobs:
            _run_local(fn, jobs, workers or min(len(jobs), os.cpu_count() or 1), ok, fail)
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


def _run_local(fn, jobs, n, ok, fail) -> None:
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
                        inflight[ex.submit(fn, *jobs[i])] = i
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
                    fut = ex.submit(fn, *jobs[i])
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
