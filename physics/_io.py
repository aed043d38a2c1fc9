"""Small shared helpers: atomic file writes and a progress-reporting parallel map."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_target(path):
    """Yield a temporary path beside ``path``; on success rename it onto ``path``, so a
    reader (or a resumed run) never sees a half-written file."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path, text: str) -> None:
    with atomic_target(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def save_figure(fig, path) -> None:
    """``fig.savefig`` atomically (format from the suffix: PNG, PDF, ...)."""
    with atomic_target(path) as tmp:
        fig.savefig(tmp, dpi=130)


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


_LIMITS = []


def _single_threaded_worker() -> None:
    from threadpoolctl import threadpool_limits

    _LIMITS.append(threadpool_limits(limits=1))  # kept referenced: the limit lasts the worker's life


def _restore(saved: dict) -> None:
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def run_parallel(fn: Callable, jobs: Iterable[tuple], on_result: Callable, executor: Executor | None = None,
                 workers: int | None = None, progress: bool = True, desc: str = "", total: int | None = None,
                 done: int = 0) -> None:
    """Run ``fn(*job)`` for every job on ``executor`` (default: a local process pool of
    ``workers``) and call ``on_result(job, result)`` in this process as each one finishes,
    with a progress bar over ``total`` (``done`` of them finished before)."""
    jobs = list(jobs)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total if total is not None else len(jobs), initial=done, desc=desc, unit="job")
    own = executor is None and bool(jobs)
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    if own:
        # one BLAS thread per worker: the sparse solves oversubscribe the cores otherwise
        # (measured: 2 workers ran slower than 1).  Forked workers get the limit from the
        # initializer; the environment covers platforms that spawn them.
        os.environ.update({k: "1" for k in _THREAD_VARS})
        ex = ProcessPoolExecutor(max_workers=workers or min(len(jobs), os.cpu_count() or 1),
                                 initializer=_single_threaded_worker)
    else:
        ex = executor
    try:
        futs = {ex.submit(fn, *job): job for job in jobs}
        _restore(saved)
        for fut in as_completed(futs):
            on_result(futs[fut], fut.result())
            if bar is not None:
                bar.update(1)
    finally:
        _restore(saved)
        if own:
            ex.shutdown(cancel_futures=True)
        if bar is not None:
            bar.close()
