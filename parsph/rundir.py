"""The output directory of a run: what makes a directory a parsph run directory, what in
it parsph wrote, the lock that a live run holds on it, and clearing it for `parsph run
--overwrite`.

A run directory is recognised by its marker, OUT/.parsph-run (JSON: the run's id, case,
start time, host and parsph version), written when `parsph run` takes the directory and
before anything else of the run; a directory written before markers existed is recognised
by the header of its run.toml. Every other entry is parsph's only if it has the name of a
file a run writes (run.toml, log.txt, timeseries.h5 and its kept copies, final.h5,
failed_<step>.h5, chain.log of slurm/chain.sbatch, checkpoints/ckpt_<step>.h5, fields/
fields_<index>.h5|xmf, fields.xmf, index.json, and the temporary files of their atomic
writes). Anything else is the user's: `parsph run` refuses a directory that holds any,
with or without `--overwrite`, and `--overwrite` removes only parsph's entries of a run
directory, so it never deletes a file parsph did not write.

The lock is a POSIX record lock (``fcntl.lockf``) on OUT/.parsph.lock, taken by rank 0 for
the life of a `run` or `restart` and released by the kernel when the process ends however
it ends (kill -9 included), so a stale lock file never blocks a later run. The file
holds the pid and host of the holder, which a refused second run and `parsph status` name.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import shlex
import socket
import struct
import time
import uuid
from pathlib import Path

LOCK_NAME = ".parsph.lock"
MARKER_NAME = ".parsph-run"
MARKER_FORMAT = "parsph-run-directory"
CHECKPOINTS, FIELDS = "checkpoints", "fields"
#: the first line of run.toml (parsph.simulation.resolved_case_toml): marks a run directory
#: that parsph wrote before it wrote markers
RUN_TOML_HEADER = "# Resolved case written by parsph"
# the temporary names of an atomic write: <name>.tmp-<pid> (parsph.io.state.atomic_path),
# <name>.tmp and its space <name>.tmp.reserve (the files all ranks write, parsph.io.collective)
_ATOMIC = r"(?:\.tmp-\d+|\.tmp(?:\.reserve)?)?"
#: what parsph writes, by directory ("" = OUT itself); entries in checkpoints/ and fields/
#: are files, never directories
OWN_NAMES = {
    "": re.compile(r"^(?:(?:run\.toml|log\.txt|timeseries\.h5|final\.h5|failed_\d+\.h5|"
                   r"timeseries\.h5\.before-step-\d+)" + _ATOMIC + r"|chain\.log|"
                   + re.escape(MARKER_NAME) + _ATOMIC + "|" + re.escape(LOCK_NAME) + r")$"),
    CHECKPOINTS: re.compile(r"^ckpt_\d{9}\.h5(?:\.tmp(?:\.reserve)?)?$"),
    FIELDS: re.compile(r"^(?:fields_\d{6,}\.(?:h5|xmf)|fields\.xmf|index\.json)" + _ATOMIC
                       + "$"),
}
#: entries that alone do not make a directory hold anything (a lock left by a refused
#: command; the log a Slurm chain writes before its first job starts the run)
HARMLESS = (LOCK_NAME, "chain.log")


def restart_command(out, *extra) -> str:
    """The command line that continues the run in `out`, quoted for a POSIX shell."""
    return " ".join(["parsph", "restart", *map(shlex.quote, [str(out), *extra])])


class RunDirError(ValueError):
    """The output directory cannot be used (held by a live run, holds a run or files
    parsph did not write, not writable): printed as one line, exit code 2."""


def is_run_dir(out) -> bool:
    """True if `out` is a parsph run directory (its marker, or an older run's run.toml)."""
    out = Path(out)
    if (out / MARKER_NAME).is_file():
        return True
    try:
        with open(out / "run.toml", encoding="utf-8") as f:
            return f.readline().startswith(RUN_TOML_HEADER)
    except (OSError, UnicodeDecodeError):
        return False


def read_marker(out) -> dict | None:
    """The marker's record of the run in `out` (None without a readable marker)."""
    try:
        doc = json.loads((Path(out) / MARKER_NAME).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("format") == MARKER_FORMAT else None


def _own(folder: str, entry: os.DirEntry) -> bool:
    if entry.is_symlink():
        return False      # what a link points to is not parsph's to remove
    if folder == "" and entry.name in (CHECKPOINTS, FIELDS):
        return entry.is_dir()
    return bool(OWN_NAMES[folder].match(entry.name)) and entry.is_file()


def scan(out) -> tuple[list[str], list[str]]:
    """(parsph's entries, foreign entries) of `out` as paths relative to it, files of
    checkpoints/ and fields/ included ('/' after a directory's name)."""
    own, foreign = [], []

    def walk(folder):
        path = Path(out) / folder
        with os.scandir(path) as it:
            entries = sorted(it, key=lambda e: e.name)
        for e in entries:
            rel = f"{folder}/{e.name}" if folder else e.name
            shown = rel + ("/" if e.is_dir() and not e.is_symlink() else "")
            if not _own(folder, e):
                foreign.append(shown)
            elif folder == "" and e.name in (CHECKPOINTS, FIELDS):
                walk(e.name)
                own.append(shown)
            else:
                own.append(shown)
    if Path(out).is_dir():
        walk("")
    return own, foreign


def holds_run(out) -> list[str]:
    """The entries of `out` that a parsph run wrote (empty: it holds no run)."""
    if not is_run_dir(out):
        return []
    own, _ = scan(out)
    return [e for e in own if "/" not in e.rstrip("/")
            and e.rstrip("/") not in (*HARMLESS, MARKER_NAME)]


def _listed(names, most=4):
    return ", ".join(names[:most]) + (f" and {len(names) - most} more" if len(names) > most
                                      else "")


def check_no_foreign(out, label) -> None:
    """RunDirError naming what in `out` parsph did not write: a run directory holds only
    parsph's files (a directory that is not a run directory holds nothing, or only the
    HARMLESS entries)."""
    own, foreign = scan(out)
    if not is_run_dir(out):
        foreign = sorted(set(foreign) | {e for e in own if e.rstrip("/") not in HARMLESS})
        if foreign:
            raise RunDirError(f"{label}: holds files that parsph did not write ("
                              f"{_listed(foreign)}) and is not a parsph run directory; "
                              f"give a new or empty directory (parsph never deletes or "
                              f"mixes with files it did not write)")
    elif foreign:
        raise RunDirError(f"{label}: holds a run and files that parsph did not write "
                          f"({_listed(foreign)}); --overwrite removes only parsph's own "
                          f"files, so move those elsewhere first")


def clear_run(out) -> list[str]:
    """Remove parsph's entries of a run directory (never the lock) and return them; a
    foreign entry stays (check_no_foreign refuses before this is reached)."""
    own, _ = scan(out)
    removed = []
    # files before their directories: scan lists a directory after its files
    for rel in own:
        path = Path(out) / rel.rstrip("/")
        if path.name == LOCK_NAME:
            continue
        if rel.endswith("/"):
            try:
                path.rmdir()
            except OSError as e:
                if e.errno != errno.ENOTEMPTY:
                    raise
                continue
        else:
            path.unlink()
        removed.append(rel)
    return removed


def write_marker(out, case_name: str) -> dict:
    """Mark `out` as the directory of a new run (atomically; rank 0 only)."""
    doc = {"format": MARKER_FORMAT, "run_id": uuid.uuid4().hex, "case": case_name,
           "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "host": socket.gethostname(),
           "pid": os.getpid()}
    from . import __version__
    doc["parsph"] = __version__
    from .io.state import write_text_atomic
    write_text_atomic(Path(out) / MARKER_NAME, json.dumps(doc, indent=1) + "\n")
    return doc


def in_use(label, holder) -> str:
    return f"{label}: in use by a running parsph ({holder}); wait for it to end or stop it first"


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
                raise RunDirError(in_use(label, holder or "holder unknown")) from None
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


def prepare_new_run(out, overwrite: bool, case_name: str = "") -> RunLock:
    """Create OUT if needed, lock it and mark it as the directory of a new run. Refused:
    a directory with files parsph did not write (checked before anything is created in
    it), and one that holds a run unless `overwrite`, which removes parsph's files of it
    first. Rank 0 only; RunDirError for the user."""
    out = Path(out)
    label = f"-o {out}"
    if out.is_dir():
        try:
            check_no_foreign(out, label)
        except RunDirError:
            # another parsph may be starting a run here this very moment (its files come
            # before its marker): name it rather than call its files foreign
            holder = lock_holder(out)
            if holder:
                raise RunDirError(in_use(label, holder)) from None
            raise
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RunDirError(f"{label}: cannot create the output directory "
                          f"({_describe(e)})") from None
    lock = RunLock(out).acquire("run", label)
    try:
        check_no_foreign(out, label)     # again, now that no other parsph can write here
        held = holds_run(out)
        if held and not overwrite:
            raise RunDirError(f"{label}: holds a run already ({_listed(held)}); continue "
                              f"it with `{restart_command(out)}`, or replace it with "
                              f"--overwrite (which removes only the files parsph wrote)")
        try:
            if is_run_dir(out):
                clear_run(out)
            write_marker(out, case_name)
        except OSError as e:
            raise RunDirError(f"{label}: cannot {'clear it for --overwrite' if held else 'mark it'}"
                              f" ({_describe(e)})") from None
    except BaseException:
        lock.release()
        raise
    return lock


def lock_existing_run(out) -> RunLock:
    """Lock the directory of a run that is to be continued (rank 0 only); a directory
    that is not a run directory is refused before anything is created in it."""
    out = Path(out)
    if not out.is_dir():
        raise RunDirError(f"{out}: no such run directory")
    if not is_run_dir(out):
        raise RunDirError(f"{out}: not a parsph run directory (no {MARKER_NAME} marker, "
                          f"no run.toml of parsph)")
    return RunLock(out).acquire("restart", str(out))


def lock_holder(out) -> str | None:
    """'pid P on host H, parsph run|restart since T' of the live process that holds the
    lock of `out`, or None when no process holds it. Read-only: F_GETLK asks who holds a
    lock without taking one (taking even a shared lock for a moment could refuse a run
    starting at that moment)."""
    path = Path(out) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        query = struct.pack(_FLOCK, fcntl.F_WRLCK, os.SEEK_SET, 0, 0, 0)
        try:
            answer = fcntl.fcntl(fd, fcntl.F_GETLK, query)
        except OSError:
            return None          # a file system without locks: nobody can hold one
        if struct.unpack(_FLOCK, answer)[0] == fcntl.F_UNLCK:
            return None
        return os.pread(fd, 4096, 0).decode(errors="replace").strip() or "holder unknown"
    finally:
        os.close(fd)


#: struct flock of Linux (l_type, l_whence, l_start, l_len, l_pid), native alignment
_FLOCK = "hhqqi4x"
