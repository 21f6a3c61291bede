"""Fault injection for the reliability tests: small file systems that fill up or cannot be
written, pausing a run's processes, and waiting on a run for as long as it makes progress
(a slow or busy machine is never a failure; a run that stops advancing is).

Mounting needs root (as the whole set-up does: scripts/setup installs with apt-get); a
machine where it is refused fails the tests that need it and says why.
"""
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

STALL_S = 180      # a run whose outputs have not changed for this long is hung


def mount_tmpfs(path, size, readonly=False):
    Path(path).mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if readonly else "")
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.fail(f"cannot mount a tmpfs at {path} (these tests fill a small file system "
                    f"and need root, as scripts/setup does): {res.stderr.strip()}",
                    pytrace=False)
    return Path(path)


def umount(path):
    subprocess.run(["umount", "-l", str(path)], capture_output=True)


def free_bytes(path):
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def fill(path, leave):
    """Allocate a filler file in the file system of `path` so that `leave` bytes stay
    free; returns the filler's path (delete it to free the space again)."""
    filler = Path(path) / "filler"
    extra = free_bytes(path) - int(leave)
    assert extra > 0, f"only {free_bytes(path)} bytes free, cannot leave {leave}"
    fd = os.open(filler, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        size = os.fstat(fd).st_size
        os.posix_fallocate(fd, 0, size + extra)
    finally:
        os.close(fd)
    return filler


def process_tree(pid):
    """pid and all its descendants (from /proc), parents first."""
    children = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop(0)
        out.append(p)
        todo += children.get(p, [])
    return out


def signal_tree(pid, sig):
    for p in process_tree(pid):
        try:
            os.kill(p, sig)
        except ProcessLookupError:
            pass


def tree_cpu_ticks(pid):
    """CPU time (clock ticks, user + system) used so far by pid and its descendants."""
    total = 0
    for p in process_tree(pid):
        try:
            with open(f"/proc/{p}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        except (OSError, IndexError, ValueError):
            pass
    return total


class Launched:
    """A command in the background, its stdout and stderr in files; waited on for as long
    as its outputs (those files and the run's log) keep changing. `cpu_is_progress` also
    counts CPU time used as progress: for commands that compute silently (analysis
    scripts, serial runs), never for MPI jobs, whose ranks spin when they hang."""

    def __init__(self, cmd, workdir, log=None, env=None, cwd=None, cpu_is_progress=False,
                 watch=()):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        n = len(list(self.workdir.glob("stdout-*")))
        self.stdout_path = self.workdir / f"stdout-{n}"
        self.stderr_path = self.workdir / f"stderr-{n}"
        self.log = Path(log) if log else None
        self.cpu_is_progress = cpu_is_progress
        self.watched = [self.log, *map(Path, watch)]   # files whose changes are progress
        with open(self.stdout_path, "w") as o, open(self.stderr_path, "w") as e:
            self.proc = subprocess.Popen([str(c) for c in cmd], stdout=o, stderr=e, env=env,
                                         cwd=cwd)

    def _progress(self):
        marks = []
        for p in (self.stdout_path, self.stderr_path, *self.watched):
            try:
                st = os.stat(p) if p else None
                marks.append((st.st_size, st.st_mtime_ns) if st else None)
            except OSError:
                marks.append(None)
        if self.cpu_is_progress:
            marks.append(tree_cpu_ticks(self.proc.pid))
        return marks

    def _wait_until(self, done, what, poll=0.1):
        last, since = self._progress(), time.monotonic()
        while not done():
            time.sleep(poll)
            now = self._progress()
            if now != last:
                last, since = now, time.monotonic()
            elif time.monotonic() - since > STALL_S:
                signal_tree(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
                raise AssertionError(f"{what}: no progress for {STALL_S} s (hung?); "
                                     f"stdout:\n{self.stdout()[-2000:]}\n"
                                     f"stderr:\n{self.stderr()[-2000:]}")

    def wait(self):
        """Exit code, once the process has ended."""
        self._wait_until(lambda: self.proc.poll() is not None, "waiting for the run to end")
        return self.proc.returncode

    def _wait_for(self, present, what, poll=0.1):
        """Until present() (fails if the process ends first)."""
        def seen():
            if present():
                return True
            if self.proc.poll() is not None:
                raise AssertionError(f"the process ended (exit {self.proc.returncode}) "
                                     f"before {what}; stderr:\n{self.stderr()[-2000:]}")
            return False
        self._wait_until(seen, f"waiting for {what}", poll)

    def wait_for_log(self, text):
        """Until `text` is in the run's log (fails if the run ends first)."""
        self._wait_for(lambda: bool(self.log and self.log.exists()
                                    and text in self.log.read_text()),
                       f"{text!r} in {self.log}")

    def wait_for_file(self, path):
        """Until `path` exists (fails if the process ends first)."""
        self._wait_for(Path(path).exists, f"{path} to appear", poll=0.01)

    def send_signal(self, sig):
        self.proc.send_signal(sig)

    def pause(self):
        signal_tree(self.proc.pid, signal.SIGSTOP)

    def resume(self):
        signal_tree(self.proc.pid, signal.SIGCONT)

    def kill(self):
        if self.proc.poll() is None:
            signal_tree(self.proc.pid, signal.SIGCONT)
            signal_tree(self.proc.pid, signal.SIGKILL)
            self.proc.wait()

    def stdout(self):
        return self.stdout_path.read_text()

    def stderr(self):
        return self.stderr_path.read_text()

    def parsph_lines(self):
        """The lines parsph itself wrote to stderr (Open MPI adds banners of its own)."""
        return [l for l in self.stderr().splitlines() if l.startswith("parsph")]


def run_watched(cmd, log=None, env=None, cwd=None, cpu_is_progress=False, watch=()):
    """subprocess.run without a deadline: the command may take as long as it needs while
    its output, its `log`, the files in `watch` (or, with `cpu_is_progress`, its CPU time)
    keep advancing; it fails as hung after STALL_S s without any. Returns a
    CompletedProcess (text)."""
    with tempfile.TemporaryDirectory(prefix="parsph-watched-") as d:
        job = Launched(cmd, d, log=log, env=env, cwd=cwd, cpu_is_progress=cpu_is_progress,
                       watch=watch)
        try:
            code = job.wait()
        finally:
            job.kill()
        return subprocess.CompletedProcess([str(c) for c in cmd], code, job.stdout(),
                                           job.stderr())


def serial_env():
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    for k in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK"):
        env.pop(k, None)
    return env


def serial_command(*args):
    return [sys.executable, "-m", "parsph.cli", *map(str, args)]
