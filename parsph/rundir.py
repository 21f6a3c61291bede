"""The output directory of a run: what makes a directory hold a run, the lock that a live
run holds on it, and clearing it for `parsph run --overwrite`.

A directory holds a run when it has any of the files a run writes (RUN_ENTRIES). `parsph
run` refuses such a directory unless told to replace it; `--overwrite` then empties it
first, so no checkpoint, field snapshot or time series of the old run survives to be
mistaken for the new one's.

The lock is a POSIX record lock (``fcntl.lockf``) on OUT/.parsph.lock, taken by rank 0 for
the life of a `run` or `restart` and released by the kernel when the process ends however
it ends (kill -9 included), so a stale lock file never blocks a later run. The file
holds the pid and host of the holder, which a refused second run names.
"""
from __future__ import annotations

import errno
import fcntl
import os
import shutil
import socket
import time
from pathlib import Path

LOCK_NAME = ".parsph.lock"
# what `parsph run` writes into OUT (failed_*.h5 and timeseries backups by pattern)
RUN_ENTRIES = ("run.toml", "log.txt", "timeseries.h5", "final.h5", "checkpoints", "fields")
RUN_PATTERNS = ("failed_*.h5", "timeseries.h5.*")


class RunDirError(ValueError):
    """The output directory cannot be used (held by a live run, holds a run, not
    writable): printed as one line, exit code 2."""


def holds_run(out) -> list[str]:
    """The entries of `out` that a parsph run wrote (empty: it holds no run)."""
    out = Path(out)
    if not out.is_dir():
        return []
    found = [name for name in RUN_ENTRIES if (out / name).exists()]
    for pattern in RUN_PATTERNS:
        found += sorted(p.name for p in out.glob(pattern))
    return found


def clear_run(out) -> None:
    """Empty a directory that holds a run (everything but the lock file)."""
    for entry in Path(out).iterdir():
        if entry.name == LOCK_NAME:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def _describe(exc: OSError) -> str:
    return exc.strerror or str(exc)


class RunLock:
    """OUT/.parsph.lock held exclusively by this process until `release()` (or exit)."""

    def __init__(self, out):
        self.path = Path(out) / LOCK_NAME
        self.fd = None

    def acquire(self, what: str, label: str) -> "RunLock":
        """Lock for `parsph what`; errors name the directory as `label`."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise RunDirError(f"{label}: cannot write there ({_describe(e)})") from None
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EACCES, errno.EAGAIN):
                holder = os.pread(fd, 4096, 0).decode(errors="replace").strip()
                os.close(fd)
                raise RunDirError(f"{label}: in use by a running parsph "
                                  f"({holder or 'holder unknown'}); wait for it to end or "
                                  f"stop it first") from None
            if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                os.close(fd)
                raise RunDirError(f"{self.path}: cannot lock ({_describe(e)})") from None
            # a file system without locks: go on unprotected rather than not at all
        os.ftruncate(fd, 0)
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        os.pwrite(fd, f"pid {os.getpid()} on host {socket.gethostname()}, parsph {what} "
                      f"since {stamp}\n".encode(), 0)
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.ftruncate(self.fd, 0)
        except OSError:
            pass
        os.close(self.fd)     # closing drops the lock
        self.fd = None


def prepare_new_run(out, overwrite: bool) -> RunLock:
    """Create OUT if needed and lock it; refuse it if it holds a run (unless `overwrite`,
    which clears it). Rank 0 only; RunDirError for the user."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RunDirError(f"-o {out}: cannot create the output directory "
                          f"({_describe(e)})") from None
    lock = RunLock(out).acquire("run", f"-o {out}")
    try:
        held = holds_run(out)
        if held and not overwrite:
            raise RunDirError(f"-o {out}: holds a run already ({', '.join(held[:4])}"
                              f"{', ...' if len(held) > 4 else ''}); continue it with "
                              f"`parsph restart {out}`, or replace it with --overwrite")
        if held:
            try:
                clear_run(out)
            except OSError as e:
                raise RunDirError(f"-o {out}: cannot clear it for --overwrite "
                                  f"({_describe(e)})") from None
    except BaseException:
        lock.release()
        raise
    return lock


def lock_existing_run(out) -> RunLock:
    """Lock the directory of a run that is to be continued (rank 0 only)."""
    out = Path(out)
    if not out.is_dir():
        raise RunDirError(f"{out}: no such run directory")
    return RunLock(out).acquire("restart", str(out))
