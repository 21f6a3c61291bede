"""The run loop: set-up from a case, stepping, output schedules, progress, stop conditions."""
from __future__ import annotations

import contextlib
import json
import math
import time as wallclock
from pathlib import Path

from . import __version__
from .case_setup import build_grid, build_motion, build_particles
from .config import Case, case_to_dict, derive, to_toml
from .diagnostics import Diagnostics, timeseries_variables
from .integrator import Solver
from .io.checkpoint import (CHECKPOINT_DIR, checkpoint_header, checkpoint_name, list_checkpoints,
                            prune_checkpoints, write_checkpoint)
from .io.fields import write_fields
from .io.state import StateFileError, write_state
from .io.timeseries import TimeseriesWriter
from .kernels import FLUID
from .parallel import make_domain, world
from .particles import ParticleSet
from .restart import (STOP_NAMES, STOP_NONE, STOP_WALL_BUDGET, StopSignals,
                      case_from_checkpoint, newest_valid_checkpoint)
from .schemes import scheme_label


def resolved_case_toml(case: Case) -> str:
    d = derive(case)
    doc = case_to_dict(case)
    doc["derived"] = {k: (float(v) if not isinstance(v, bool) else v)
                      for k, v in d.__dict__.items()}
    doc["derived"]["label"] = scheme_label(case)
    doc["derived"]["code_version"] = __version__
    return "# Resolved case written by parsph " + __version__ + "\n" + to_toml(doc)


class Schedule:
    """Events at t = k * every (k = 0, 1, ...): `due(t)` is true once t has reached the
    next one; `advance(t)` moves past t."""

    def __init__(self, every, next_index=0):
        self.every = every
        self.next_index = next_index

    def resumed(self, stored_every, stored_next, t):
        """Continue a schedule from a checkpoint; a changed interval restarts after t."""
        if stored_every == self.every:
            self.next_index = int(stored_next)
        else:
            self.advance(t)
        return self

    @property
    def next_time(self):
        return self.next_index * self.every if self.every > 0 else math.inf

    def due(self, t):
        return self.every > 0 and t >= self.next_time - 1e-9 * self.every

    def advance(self, t):
        if self.every <= 0:
            return
        self.next_index = int(math.floor(t / self.every + 1e-9)) + 1


class Logger:
    """OUT/log.txt and stdout, from rank 0 only (`active` False elsewhere)."""

    def __init__(self, path, echo=True, active=True):
        self.active = active
        self.file = open(path, "a", buffering=1) if active else None
        self.echo = echo and active

    def __call__(self, msg):
        if not self.active:
            return
        self.file.write(msg + "\n")
        if self.echo:
            print(msg, flush=True)

    def close(self):
        if self.file:
            self.file.close()


def build_solver(case: Case, domain=None, checkpoint=None):
    """The Solver at t = 0, or continuing from `checkpoint` = (this rank's rows, attrs)."""
    d = derive(case)
    particles = build_particles(case, d)
    motion = build_motion(case)
    grid = build_grid(case, d, particles.pos_ref, motion)   # from the initial layout only
    domain = domain or make_domain()
    domain.set_grid(grid)
    if checkpoint is None:
        return Solver(case, d, particles, motion, domain)
    rows, a = checkpoint
    del particles
    domain.start_distributed()
    s = Solver(case, d, ParticleSet(**rows), motion, domain, time=a["time"], step=a["step"],
               dt=a["dt_next"], rhoref=a["rhoref"], n_lost=a["n_lost"], resumed=True)
    s.n_dt_min = int(a["n_dt_min"])
    s.n_fluid_initial = int(a["n_fluid_initial"])
    return s


class Run:
    """A run from t = 0 (`Run(case, out)`), or continued from a checkpoint
    (`Run.restart(out, overrides)`)."""

    def __init__(self, case: Case, out_dir, echo=True, resume=None, domain=None):
        self.case = case
        self.out = Path(out_dir)
        self.root = world()[0] == 0
        if self.root:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "run.toml").write_text(resolved_case_toml(case))
        self.log = Logger(self.out / "log.txt", echo=echo, active=self.root)
        self.label = scheme_label(case)
        t0 = wallclock.perf_counter()
        self.solver = build_solver(case, domain, resume and (resume[1], resume[2]))
        s = self.solver
        own = s.domain.owned(s.p)
        n_f = s.domain.allsum(int((s.p.kind[own] == FLUID).sum()))
        self.n_total = s.domain.allsum(int(s.p.kind[own].size))
        start = (f"restart from {resume[0]} at t = {s.time:.6f} s, step {s.step_count}"
                 if resume else "start")
        self.log(f"parsph {__version__}: {case.case.name} ({self.label}), {start}: {n_f} "
                 f"fluid + {self.n_total - n_f} wall particles on {s.domain.size} rank(s), "
                 f"h = {s.d.h:g} m, c0 = {s.d.c0:.4g} m/s, "
                 f"dt = {s.dt:.3e} s, rhoref = {s.rhoref:.6f}; set-up "
                 f"{wallclock.perf_counter() - t0:.1f} s")
        per_rank = s.domain.allgather(int((s.p.kind[own] == FLUID).sum()))
        if s.domain.size > 1:
            self.log(f"fluid particles per rank at t = {s.time:g} s: "
                     + " ".join(map(str, per_rank)))
        self.diag = Diagnostics(s)
        attrs = {"case": case.case.name, "label": self.label, "code_version": __version__,
                 "derived": json.loads(json.dumps(s.d.__dict__))}
        out, ck = case.output, case.checkpoint
        self.ts_schedule = Schedule(out.timeseries_every)
        self.fields_schedule = Schedule(out.fields_every)
        self.ckpt_schedule = Schedule(ck.every_sim_time)
        self.field_index = 0
        self.rows = 0
        self.last_row_time = -math.inf
        if resume:
            r = resume[2]["run"]
            self.ts_schedule.resumed(r["timeseries_every"], r["timeseries_next"], s.time)
            self.fields_schedule.resumed(r["fields_every"], r["fields_next"], s.time)
            self.ckpt_schedule.resumed(r["checkpoint_every"], r["checkpoint_next"], s.time)
            self.field_index = int(r["field_index"])
            self.rows = int(r["rows"])
            self.last_row_time = float(r["last_row_time"])
        else:
            self.ckpt_schedule.advance(s.time)     # no checkpoint of the initial state
        self.ts = None
        if self.root:
            self.ts = TimeseriesWriter(self.out / "timeseries.h5", timeseries_variables(case),
                                       attrs, resume_rows=self.rows if resume else None)
        self.last_checkpoint_step = s.step_count if resume else -1
        self.last_checkpoint = resume[0] if resume else None

    @classmethod
    def restart(cls, out_dir, overrides=(), echo=True):
        """Continue the run in `out_dir` from its newest intact checkpoint, on this job's
        rank count; `overrides` may change only what restart.RESTARTABLE_* allow."""
        domain = make_domain()
        warnings = []
        say = print if domain.rank == 0 else (lambda *a, **k: None)

        def warn(msg):
            warnings.append(msg)
            say(msg, flush=True)

        path, rows, attrs = newest_valid_checkpoint(out_dir, domain, warn)
        _, case = case_from_checkpoint(attrs, overrides, str(Path(out_dir).resolve()))
        run = cls(case, out_dir, echo=echo, resume=(path, rows, attrs), domain=domain)
        for msg in warnings:
            if run.log.file:
                run.log.file.write(msg + "\n")
        return run

    def write_outputs(self, final=False):
        s = self.solver
        if self.ts_schedule.due(s.time) or (final and s.time > self.last_row_time):
            row = self.diag.row()
            if self.ts is not None:
                self.ts.append(s.time, row)
            self.rows += 1
            self.last_row_time = s.time
            if self.ts_schedule.due(s.time):
                self.ts_schedule.advance(s.time)
        if self.fields_schedule.due(s.time) or final:
            fields = self.diag.fields()
            if self.root:
                write_fields(self.out, self.field_index, s.time, fields)
            self.field_index += 1
            if self.fields_schedule.due(s.time):
                self.fields_schedule.advance(s.time)
        self.diag.press = None

    def final_state(self):
        s = self.solver
        return s.domain.gather(s.p.state()), {
            "time": s.time, "step": s.step_count, "dt_next": s.dt, "rhoref": s.rhoref,
            "n_lost": s.n_lost, "n_fluid_initial": s.n_fluid_initial, "n_dt_min": s.n_dt_min,
            "label": self.label, "code_version": __version__,
            "case_toml": resolved_case_toml(self.case), "ranks": s.domain.size,
            "n_migrated": s.domain.n_migrated, "n_rebalances": s.domain.n_rebalances}

    def checkpoint_attrs(self):
        s = self.solver
        return {
            "time": s.time, "step": s.step_count, "dt_next": s.dt, "rhoref": s.rhoref,
            "n_lost": s.n_lost, "n_fluid_initial": s.n_fluid_initial, "n_dt_min": s.n_dt_min,
            "label": self.label, "code_version": __version__, "ranks": s.domain.size,
            "case_toml": to_toml(case_to_dict(self.case)),
            "motion": {"prescribed": "positions, velocities and accelerations of the walls "
                       "are functions of time only", "time": s.time},
            "run": {"timeseries_every": self.ts_schedule.every,
                    "timeseries_next": self.ts_schedule.next_index,
                    "fields_every": self.fields_schedule.every,
                    "fields_next": self.fields_schedule.next_index,
                    "checkpoint_every": self.ckpt_schedule.every,
                    "checkpoint_next": self.ckpt_schedule.next_index,
                    "field_index": self.field_index, "rows": self.rows,
                    "last_row_time": self.last_row_time}}

    def write_checkpoint(self):
        """Checkpoint the state at the end of the current step (collective)."""
        s = self.solver
        if self.last_checkpoint_step == s.step_count:
            return self.last_checkpoint
        path = self.out / CHECKPOINT_DIR / checkpoint_name(s.step_count)
        own = s.domain.owned(s.p)
        rows = {k: v[own] for k, v in s.p.state().items()}
        t0 = wallclock.perf_counter()
        write_checkpoint(path, s.domain, rows, self.checkpoint_attrs())
        if self.root:
            prune_checkpoints(self.out, self.case.checkpoint.keep)
        self.log(f"checkpoint {path} at t = {s.time:.6f} s, step {s.step_count} "
                 f"({wallclock.perf_counter() - t0:.2f} s)")
        self.last_checkpoint_step = s.step_count
        self.last_checkpoint = path
        if self.ckpt_schedule.due(s.time):
            self.ckpt_schedule.advance(s.time)
        return path

    def stop_request(self, wall_start, last_ckpt_wall):
        """(stop code, wall checkpoint due), agreed by all ranks."""
        now = wallclock.perf_counter()
        code = self.signals.requested
        budget = self.case.time.wall_budget
        if budget > 0 and now - wall_start >= budget:
            code = max(code, STOP_WALL_BUDGET)
        every = self.case.checkpoint.every_wall_time
        due = int(every > 0 and now - last_ckpt_wall >= every)
        agreed = self.solver.domain.allmax(2 * code + due)
        return agreed // 2, bool(agreed % 2) or agreed // 2 != STOP_NONE

    def run(self, t_end=None, signals=None):
        """Step to t_end (or max_steps); returns the stop code (0 = reached the end).
        `signals`: a StopSignals the caller installed for the whole process (the CLI);
        by default the handlers are installed for the run loop only."""
        s = self.solver
        t_end = self.case.time.t_end if t_end is None else t_end
        max_steps = self.case.time.max_steps
        self.write_outputs()
        every = self.case.output.progress_every
        start = last = last_ckpt = wallclock.perf_counter()
        step0, t_start, n_logged_lost = s.step_count, s.time, 0
        stop = STOP_NONE
        scope = contextlib.nullcontext(signals) if signals is not None else StopSignals()
        with scope as self.signals:
            try:
                while s.time < t_end and not (max_steps and s.step_count >= max_steps):
                    s.step()
                    self.write_outputs()
                    for line in s.lost_log[n_logged_lost:]:
                        self.log(line)
                    n_logged_lost = len(s.lost_log)
                    now = wallclock.perf_counter()
                    if now - last >= every:
                        last = now
                        self.progress(now - start, s.step_count - step0, s.time - t_start,
                                      t_end)
                    stop, wall_due = self.stop_request(start, last_ckpt)
                    if self.ckpt_schedule.due(s.time) or wall_due:
                        self.write_checkpoint()
                        last_ckpt = wallclock.perf_counter()
                    if stop != STOP_NONE:
                        break
            finally:
                for line in s.lost_log[n_logged_lost:]:
                    self.log(line)
        elapsed = wallclock.perf_counter() - start
        steps = s.step_count - step0
        rate = (f"{steps} steps in {elapsed:.1f} s ({steps / max(elapsed, 1e-9):.1f} steps/s, "
                f"{steps * self.n_total / max(elapsed, 1e-9):.3g} particle-steps/s)")
        if stop != STOP_NONE:
            self.log(f"stopped on {STOP_NAMES[stop]} at t = {s.time:.6f} s, step "
                     f"{s.step_count}: {rate}; checkpoint {self.last_checkpoint}; continue "
                     f"with: parsph restart {self.out}")
            self.close()
            return stop
        if self.case.checkpoint.at_end:
            self.write_checkpoint()
        self.write_outputs(final=True)
        fields, attrs = self.final_state()
        if self.root:
            write_state(self.out / "final.h5", fields, attrs)
        self.log(f"done: t = {s.time:.6f} s, {rate}, "
                 f"{s.n_lost} particles lost, {s.n_dt_min} steps at dt_min, "
                 f"{s.domain.n_migrated} migrations, {s.domain.n_rebalances} re-cuts; "
                 f"final state {self.out / 'final.h5'}")
        self.close()
        return STOP_NONE

    def close(self):
        if self.ts is not None:
            self.ts.close()
        self.log.close()

    def progress(self, elapsed, steps, sim_elapsed, t_end):
        s = self.solver
        rate = steps / elapsed if elapsed > 0 else 0.0
        sim_rate = sim_elapsed / elapsed if elapsed > 0 else 0.0
        eta = (t_end - s.time) / sim_rate if sim_rate > 0 else math.inf
        self.log(f"t = {s.time:.4f} / {t_end:g} s  step {s.step_count}  dt {s.dt:.3e} s  "
                 f"{rate:.1f} steps/s  {rate * self.n_total:.3g} particle-steps/s  "
                 f"work imbalance {s.domain.imbalance(s.p):.2f} ({s.domain.n_rebalances} "
                 f"re-cuts)  ETA {format_duration(eta)}")


def format_duration(seconds):
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}"


def run_status(out_dir):
    """(finished, one line) for the run in `out_dir`, from its newest intact checkpoint:
    finished when that checkpoint is at or past the end its case asks for."""
    import tomllib
    for _, path in list_checkpoints(out_dir):
        try:
            a = checkpoint_header(path)
        except StateFileError:
            continue
        tm = tomllib.loads(a["case_toml"]).get("time", {})
        t_end, max_steps = float(tm.get("t_end", 0.0)), int(tm.get("max_steps", 0))
        finished = a["time"] >= t_end or bool(max_steps and a["step"] >= max_steps)
        return finished, (f"{'finished' if finished else 'unfinished'}: t = {a['time']:.6f}"
                          f" / {t_end:g} s, step {a['step']}, newest checkpoint {path}")
    raise StateFileError(f"{out_dir}: no intact checkpoint")
