"""How far a run got, read from its directory alone (`parsph status OUT`): its lock (is it
running?), its newest intact checkpoint, its failed-state files, its final state and its
log. What `restart` would do is decided from the same facts, so that `status` never calls
a run finished that `restart` would continue, nor the other way round.

Exit codes of `parsph status` (STATUS_*): 0 finished (t_end reached, final state written);
1 can be continued with `parsph restart OUT` (stopped on a signal or a wall budget, killed,
stopped by a full disk, or at its end without its final state); 2 nothing to continue (no
such directory, not a run directory, no intact checkpoint); 3 failed (a physics stop);
4 running now (a live `run` or `restart` holds the directory's lock); 5 stopped at
time.max_steps before t_end (continue with `parsph restart OUT --set time.max_steps=0`).
"""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

from .io.checkpoint import checkpoint_header, list_checkpoints, read_checkpoint
from .io.state import StateFileError, state_header
from .rundir import is_run_dir, lock_holder, restart_command
from .runlog import read_pieces

(STATUS_FINISHED, STATUS_UNFINISHED, STATUS_NOTHING, STATUS_FAILED, STATUS_RUNNING,
 STATUS_MAX_STEPS) = range(6)
FINAL_STATE = "final.h5"


def failed_state_name(step: int) -> str:
    return f"failed_{int(step):09d}.h5"


def failed_states(out_dir):
    """[(step, path)] of the failed-state files of a run, newest first."""
    found = [(int(m.group(1)), p) for p in Path(out_dir).glob("failed_*.h5")
             if (m := re.match(r"^failed_(\d+)\.h5$", p.name))]
    return sorted(found, reverse=True)


def end_of(attrs) -> tuple[float, int]:
    """(t_end, max_steps) of the case a checkpoint or state file records."""
    tm = tomllib.loads(attrs["case_toml"]).get("time", {})
    return float(tm.get("t_end", 0.0)), int(tm.get("max_steps", 0))


def at_end(t_end: float, max_steps: int, time: float, step: int) -> bool:
    """Whether a state at `time`, `step` is where a run to t_end / max_steps stops."""
    return time >= t_end or bool(max_steps and step >= max_steps)


def final_state(out_dir) -> dict | None:
    """The attributes of the run's complete final state, None when there is none."""
    try:
        return state_header(Path(out_dir) / FINAL_STATE)
    except StateFileError:
        return None


def end_written(out_dir, step: int) -> bool:
    """Whether the final state of a run that ended at `step` was written (the last of a
    run's end outputs, after its final time-series row and snapshot)."""
    final = final_state(out_dir)
    return final is not None and int(final.get("step", -1)) == int(step)


def newest_intact_checkpoint(out_dir):
    """(path, attrs) of the newest checkpoint that reads back with its checksums, as
    `restart` reads it; None if there is none."""
    from .parallel import SerialDomain
    for _, path in list_checkpoints(out_dir):
        try:
            _, attrs = read_checkpoint(path, SerialDomain(None))
        except StateFileError:
            continue
        return path, attrs
    return None


def no_checkpoint_reason(out_dir) -> str:
    """Why a run directory holds no checkpoint to continue from, from its log."""
    pieces = read_pieces(out_dir)
    if not pieces:
        return "no checkpoint, and its log.txt has no start line (the run never started)"
    last = pieces[-1]
    where = f"t = {last.t_end:.6f} s, step {last.step_end}"
    if last.ended.startswith("stopped:"):
        return (f"no checkpoint: the run {last.ended} at {where}, before its first "
                f"checkpoint; start it again with `parsph run CASE -o {out_dir} --overwrite`")
    if last.closed:
        return (f"no checkpoint: the run ended ({last.ended}) at {where} without one "
                f"(checkpoint.every_sim_time, every_wall_time and at_end)")
    return (f"no checkpoint: the run was killed (or its log stopped) at {where} or later, "
            f"before its first checkpoint; start it again with `parsph run CASE -o "
            f"{out_dir} --overwrite`")


def _write_stop(out_dir, step):
    """The reason of a run's last piece when it stopped on a failed write at `step` or
    later (None otherwise)."""
    pieces = read_pieces(out_dir)
    if pieces and pieces[-1].ended.startswith("stopped:") and pieces[-1].step_end >= step:
        return pieces[-1].ended[len("stopped: "):], pieces[-1]
    return None


def run_status(out_dir):
    """(exit code, one line) for the run in `out_dir` (the module docstring lists the
    codes)."""
    out = Path(out_dir)
    if not out.is_dir():
        return STATUS_NOTHING, f"{out_dir}: no such directory"
    if not is_run_dir(out):
        return STATUS_NOTHING, f"{out_dir}: not a parsph run directory"
    holder = lock_holder(out)
    if holder is not None:
        pieces = read_pieces(out)
        got = (f", at t = {pieces[-1].t_end:.6f} s, step {pieces[-1].step_end} by its log"
               if pieces else "")
        return STATUS_RUNNING, f"running: {holder}{got}"
    newest = newest_intact_checkpoint(out)
    for step, path in failed_states(out):
        if newest is not None and newest[1]["step"] > step:
            break
        try:
            a = checkpoint_header(path)
        except StateFileError:
            continue
        return STATUS_FAILED, (f"failed at t = {a['time']:.6f} s, step {a['step']}: "
                               f"{a.get('failure', 'unknown reason')} (state in {path})")
    if newest is None:
        found = list_checkpoints(out)
        if found:
            return STATUS_NOTHING, (f"{out_dir}: no intact checkpoint (none of its "
                                    f"{len(found)} checkpoint(s) reads back with its "
                                    f"checksums)")
        return STATUS_NOTHING, f"{out_dir}: {no_checkpoint_reason(out)}"
    path, a = newest
    t_end, max_steps = end_of(a)
    where = f"t = {a['time']:.6f} / {t_end:g} s, step {a['step']}, newest checkpoint {path}"
    final = final_state(out)
    stopped = _write_stop(out, a["step"])
    if final is not None and int(final.get("step", -1)) >= a["step"]:
        # the end outputs follow the last checkpoint (or there is none at the end)
        t, step = float(final["time"]), int(final["step"])
        where = (f"t = {t:.6f} / {t_end:g} s, step {step}, final state {out / FINAL_STATE}, "
                 f"newest checkpoint {path}")
        if t >= t_end:
            return STATUS_FINISHED, f"finished: {where}"
        return STATUS_MAX_STEPS, (f"stopped at time.max_steps = {max_steps} before t_end: "
                                  f"{where}; continue with "
                                  f"`{restart_command(out, '--set', 'time.max_steps=0')}`")
    cause = None
    if stopped:
        cause = "disk full" if "No space left" in stopped[0] else "a write failed"
    if at_end(t_end, max_steps, a["time"], a["step"]):
        why = f"stopped: {cause} ({stopped[0]})" if stopped else "stopped (killed?)"
        return STATUS_UNFINISHED, (f"{why} at its end, before its final state was written: "
                                   f"{where}; `{restart_command(out)}` writes it")
    if stopped:
        return STATUS_UNFINISHED, (f"stopped: {cause} at t = {stopped[1].t_end:.6f} s, step "
                                   f"{stopped[1].step_end} ({stopped[0]}): {where}; "
                                   f"`{restart_command(out)}` continues once it can write")
    return STATUS_UNFINISHED, f"unfinished: {where}"
