"""The pieces of a run, read back from its log.txt: a long run is stepped in pieces (each
`parsph run` or `parsph restart`, up to a signal, a wall budget, a failure, a kill or the
end), and a reader of its results wants to know how it was split, on how many ranks, how
fast each piece went, and which steps a killed piece lost and the next one recomputed.

Everything here is read from the lines `Run` writes (parsph/simulation.py): the opening
line of a piece ("..., start: ... on N rank(s)" or "..., restart from CKPT at t = T s,
step S: ..."), its checkpoint and progress lines, and its closing line ("stopped on SIG",
"done:", "FAILED", "STOPPED:"). A piece without a closing line was killed (or is still
running): its end is the furthest step its log shows, and its wall time is unknown.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

_OPENING = re.compile(r"^parsph \S+: .*?, (?:start|restart from (?P<ckpt>.+?) at t = "
                      r"(?P<t>\S+) s, step (?P<step>\d+)): \d+ fluid \+ \d+ wall particles "
                      r"on (?P<ranks>\d+) rank\(s\)")
_PROGRESS = re.compile(r"^t = (?P<t>\S+) / \S+ s  step (?P<step>\d+)")
_CHECKPOINT = re.compile(r"^checkpoint (?P<path>.+?) at t = (?P<t>\S+) s, step (?P<step>\d+)")
_STOPPED = re.compile(r"^stopped on (?P<why>\S+) at t = (?P<t>\S+) s, step (?P<step>\d+): "
                      r"(?P<steps>\d+) steps in (?P<wall>\S+) s")
_DONE = re.compile(r"^done: (?:t = (?P<t>[^ ,]+) s|time\.max_steps = \d+ reached at t = "
                   r"(?P<t_max>\S+) s).*?, (?P<steps>\d+) steps in (?P<wall>\S+) s")
_FAILED = re.compile(r"^FAILED at t = (?P<t>\S+) s, step (?P<step>\d+): (?P<why>.*)")
# a failed write (logged as "STOPPED: <why>; the newest ..." before it said where)
_WRITE_STOP = re.compile(r"^STOPPED(?: at t = (?P<t>\S+) s, step (?P<step>\d+))?: (?P<why>.*?)"
                         r"(?:; (?P<steps>\d+) steps in (?P<wall>\S+) s)?; the newest "
                         r"checkpoint is")
#: log lines of a restart that qualify its exactness, and what the table says of them
_SOFTWARE_REMARKS = {
    "warning: this restart computes with other software": "other software than its "
    "checkpoint's: may part from an uninterrupted run",
    "note: the checkpoint does not record the software": "its checkpoint records no software",
}

#: how a piece without a closing line is described
NO_END = "no end line: killed, or still running"


@dataclass
class Piece:
    """One `parsph run` / `parsph restart` of a run. Times in s of simulated time, wall in
    s of wall-clock time (None where the log does not say: a killed piece)."""
    source: str          # "start", or the checkpoint file it restarted from
    t_start: float
    step_start: int
    ranks: int
    t_end: float
    step_end: int
    wall: float | None = None
    ended: str = NO_END
    last_checkpoint: str | None = None
    remarks: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return self.step_end - self.step_start

    @property
    def closed(self) -> bool:
        return self.ended != NO_END


def parse_pieces(lines) -> list[Piece]:
    """The pieces of a run, in the order of its log's lines (see the module docstring)."""
    pieces: list[Piece] = []
    for line in lines:
        if m := _OPENING.match(line):
            restart = m["ckpt"] is not None
            t, step = (float(m["t"]), int(m["step"])) if restart else (0.0, 0)
            pieces.append(Piece(Path(m["ckpt"]).name if restart else "start", t, step,
                                int(m["ranks"]), t, step))
            continue
        if not pieces or pieces[-1].closed:
            continue
        piece = pieces[-1]
        remark = next((r for start, r in _SOFTWARE_REMARKS.items() if line.startswith(start)),
                      None)
        if remark:
            piece.remarks.append(remark)
        elif m := _CHECKPOINT.match(line):
            piece.last_checkpoint = Path(m["path"]).name
            _reach(piece, float(m["t"]), int(m["step"]))
        elif m := _PROGRESS.match(line):
            _reach(piece, float(m["t"]), int(m["step"]))
        elif m := _STOPPED.match(line):
            piece.t_end, piece.step_end = float(m["t"]), int(m["step"])
            piece.wall, piece.ended = float(m["wall"]), f"stopped on {m['why']}"
        elif m := _DONE.match(line):
            piece.t_end = float(m["t"] if m["t"] is not None else m["t_max"])
            piece.step_end = piece.step_start + int(m["steps"])
            piece.wall = float(m["wall"])
            piece.ended = "done" if m["t"] is not None else "done (time.max_steps)"
        elif m := _FAILED.match(line):
            _reach(piece, float(m["t"]), int(m["step"]))
            piece.ended = f"failed: {m['why']}"
        elif m := _WRITE_STOP.match(line):
            piece.ended = f"stopped: {m['why']}"
            if m["step"] is not None:      # where it stopped, not its last progress line
                piece.t_end, piece.step_end = float(m["t"]), int(m["step"])
                piece.wall = float(m["wall"])
    return pieces


def _reach(piece, t, step):
    if step >= piece.step_end:
        piece.t_end, piece.step_end = t, step


def read_pieces(out_dir) -> list[Piece]:
    """The pieces of the run in `out_dir` (none if it has no log.txt)."""
    log = Path(out_dir) / "log.txt"
    return parse_pieces(log.read_text().splitlines()) if log.exists() else []


def recomputed_steps(pieces) -> list[int]:
    """For each piece, the steps of the piece before it that it computed again: a piece
    that restarts from a checkpoint older than where the previous piece got to (it was
    killed after that checkpoint) repeats those steps. At least that many: a killed piece
    may have stepped past its last log line."""
    return [0] + [max(0, before.step_end - after.step_start)
                  for before, after in zip(pieces, pieces[1:])]


def pieces_table(pieces) -> str:
    """A Markdown table of the pieces and a line that sums them up."""
    if not pieces:
        return summary(pieces) + "\n"
    again = recomputed_steps(pieces)
    rows = ["| piece | from | ranks | t [s] | step | to t [s] | step | steps | wall [s] | "
            "steps/s | ended |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, (p, n_again) in enumerate(zip(pieces, again), 1):
        known = "" if p.closed else "≥ "
        wall = "" if p.wall is None else f"{p.wall:.1f}"
        rate = "" if p.wall is None or p.wall <= 0 else f"{p.steps / p.wall:.1f}"
        note = f"; {n_again} steps of piece {k - 1} again" if n_again else ""
        last = f" (newest checkpoint {p.last_checkpoint})" if not p.closed and \
            p.last_checkpoint else ""
        rows.append(f"| {k} | {p.source} | {p.ranks} | {p.t_start:.6f} | {p.step_start} | "
                    f"{known}{p.t_end:.6f} | {known}{p.step_end} | {known}{p.steps} | "
                    f"{wall} | {rate} | {'; '.join([p.ended + last, *p.remarks])}{note} |")
    return "\n".join(rows) + "\n\n" + summary(pieces) + "\n"


def summary(pieces) -> str:
    """One line: pieces, steps, recomputed steps, wall time, rank counts."""
    if not pieces:
        return "no pieces (the log has no opening line)"
    again = sum(recomputed_steps(pieces))
    computed = sum(p.steps for p in pieces)
    timed = [p.wall for p in pieces if p.wall is not None]
    untimed = len(pieces) - len(timed)
    ranks = sorted({p.ranks for p in pieces})
    line = (f"{len(pieces)} piece(s) from t = {pieces[0].t_start:.6f} to "
            f"{pieces[-1].t_end:.6f} s: {pieces[-1].step_end - pieces[0].step_start} steps, "
            f"{computed} computed ({again} again, by restarts from behind where the piece "
            f"before got); {sum(timed):.1f} s of wall "
            f"time in the {len(timed)} piece(s) that say")
    if untimed:
        line += f" ({untimed} without: killed, failed or still running)"
    return line + f"; on {', '.join(map(str, ranks))} rank(s)"
