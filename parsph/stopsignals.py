"""Stop requests: SIGTERM / SIGUSR1 (what Slurm sends before a time limit), SIGINT (Ctrl-C),
SIGHUP (a closed terminal) and the wall-clock budget. Imports nothing heavy, so the command
line can install the handlers first thing."""
from __future__ import annotations

import signal

#: Stop requests, in increasing priority (the code is reduced with max over the ranks).
STOP_NONE, STOP_WALL_BUDGET, STOP_SIGUSR1, STOP_SIGHUP, STOP_SIGINT, STOP_SIGTERM = range(6)
STOP_NAMES = {STOP_WALL_BUDGET: "the wall-clock budget (time.wall_budget)",
              STOP_SIGUSR1: "SIGUSR1", STOP_SIGHUP: "SIGHUP", STOP_SIGINT: "SIGINT",
              STOP_SIGTERM: "SIGTERM"}


class StopSignals:
    """SIGTERM, SIGUSR1, SIGINT and SIGHUP only record that a stop was asked for; the run
    ends its step, checkpoints and exits 0 (Slurm sends SIGTERM/SIGUSR1 before a time
    limit). A second SIGINT while the first is pending interrupts at once (exit 130, no
    checkpoint): Ctrl-C twice for a user who will not wait for the step to end.

    As a context manager (library use: `Run.run()`), the handlers are installed for the
    run loop and restored afterwards. The command line calls `install()` once, first
    thing, and keeps the handlers for the life of the process, so that a signal during
    set-up stops the run after its first step, and one that arrives after the last step
    (Slurm's warning may) does not kill the process while it writes its final files."""

    _codes = {signal.SIGTERM: STOP_SIGTERM, signal.SIGUSR1: STOP_SIGUSR1,
              signal.SIGINT: STOP_SIGINT, signal.SIGHUP: STOP_SIGHUP}

    def __init__(self):
        self.requested = STOP_NONE
        self.interrupted = False
        self._previous = {}

    def _handler(self, signum, frame):
        if signum == signal.SIGINT and self.interrupted:
            raise KeyboardInterrupt
        self.interrupted = self.interrupted or signum == signal.SIGINT
        self.requested = max(self.requested, self._codes[signum])

    def install(self):
        for sig in self._codes:
            try:
                self._previous[sig] = signal.signal(sig, self._handler)
            except ValueError:          # not the main thread: leave signals alone
                pass
        return self

    def __enter__(self):
        return self.install()

    def __exit__(self, *exc):
        for sig, old in self._previous.items():
            signal.signal(sig, old)
        self._previous.clear()
