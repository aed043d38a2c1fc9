"""Files written safely: atomic writes, a per-folder writer lock, duplicate-key-checked
JSON and figures.

``atomic_target`` writes to a temporary name unique to the writer (``.<stem>.<pid>.<random>.tmp<suffix>``
in the same folder) and renames it onto the target, so a reader never sees a half-written
file and two writers never share a temporary file.  ``folder_lock`` is an exclusive
``flock`` on a lock file: the kernel drops it when the holder dies, so a stale lock never
blocks the next run.
"""

from __future__ import annotations

import json
import os
import re
import threading
import uuid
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


def save_figure(fig, path, **savefig) -> None:
    """``fig.savefig`` atomically (format from the suffix: PNG, PDF, ...), at 130 dpi unless
    ``savefig`` (more ``savefig`` options) says otherwise."""
    with atomic_target(path) as tmp:
        fig.savefig(tmp, **{"dpi": 130, **savefig})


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
