"""The run loop: set-up from a case, stepping, output schedules, progress, stop conditions."""
from __future__ import annotations

import json
import math
import time as wallclock
from pathlib import Path

from . import __version__
from .case_setup import build_grid, build_motion, build_particles
from .config import Case, case_to_dict, derive, to_toml
from .diagnostics import Diagnostics, timeseries_variables
from .integrator import Solver
from .io.fields import write_fields
from .io.state import write_state
from .io.timeseries import TimeseriesWriter
from .kernels import FLUID
from .parallel import make_domain, world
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

    @property
    def next_time(self):
        return self.next_index * self.every if self.every > 0 else math.inf

    def due(self, t):
        return self.every > 0 and t >= self.next_time - 1e-9 * self.every

    def advance(self, t):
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


def build_solver(case: Case, domain=None):
    d = derive(case)
    particles = build_particles(case, d)
    motion = build_motion(case)
    grid = build_grid(case, d, particles.pos_ref, motion)
    domain = domain or make_domain(grid)
    return Solver(case, d, particles, motion, domain)


class Run:
    def __init__(self, case: Case, out_dir, echo=True):
        self.case = case
        self.out = Path(out_dir)
        self.root = world()[0] == 0
        if self.root:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "run.toml").write_text(resolved_case_toml(case))
        self.log = Logger(self.out / "log.txt", echo=echo, active=self.root)
        self.label = scheme_label(case)
        t0 = wallclock.perf_counter()
        self.solver = build_solver(case)
        s = self.solver
        own = s.domain.owned(s.p)
        n_f = s.domain.allsum(int((s.p.kind[own] == FLUID).sum()))
        self.n_total = s.domain.allsum(int(s.p.kind[own].size))
        self.log(f"parsph {__version__}: {case.case.name} ({self.label}), {n_f} fluid + "
                 f"{self.n_total - n_f} wall particles on {s.domain.size} rank(s), "
                 f"h = {s.d.h:g} m, c0 = {s.d.c0:.4g} m/s, "
                 f"dt0 = {s.dt:.3e} s, rhoref = {s.rhoref:.6f}; set-up "
                 f"{wallclock.perf_counter() - t0:.1f} s")
        per_rank = s.domain.allgather(int((s.p.kind[own] == FLUID).sum()))
        if s.domain.size > 1:
            self.log(f"fluid particles per rank at t = {s.time:g} s: "
                     + " ".join(map(str, per_rank)))
        self.diag = Diagnostics(s)
        attrs = {"case": case.case.name, "label": self.label, "code_version": __version__,
                 "derived": json.loads(json.dumps(s.d.__dict__))}
        self.ts = (TimeseriesWriter(self.out / "timeseries.h5", timeseries_variables(case),
                                    attrs) if self.root else None)
        self.rows = 0
        out = case.output
        self.ts_schedule = Schedule(out.timeseries_every)
        self.fields_schedule = Schedule(out.fields_every)
        self.field_index = 0

    def write_outputs(self, final=False):
        s = self.solver
        if self.ts_schedule.due(s.time) or (final and self.rows and
                                            s.time > self.last_row_time):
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

    def run(self, t_end=None):
        s = self.solver
        t_end = self.case.time.t_end if t_end is None else t_end
        max_steps = self.case.time.max_steps
        self.last_row_time = -math.inf
        self.write_outputs()
        every = self.case.output.progress_every
        start = last = wallclock.perf_counter()
        step0, t_start, n_logged_lost = s.step_count, s.time, 0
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
                    self.progress(now - start, s.step_count - step0, s.time - t_start, t_end)
        finally:
            for line in s.lost_log[n_logged_lost:]:
                self.log(line)
        elapsed = wallclock.perf_counter() - start
        self.write_outputs(final=True)
        fields, attrs = self.final_state()
        if self.root:
            write_state(self.out / "final.h5", fields, attrs)
            self.ts.close()
        steps = s.step_count - step0
        self.log(f"done: t = {s.time:.6f} s, {steps} steps in {elapsed:.1f} s "
                 f"({steps / max(elapsed, 1e-9):.1f} steps/s, "
                 f"{steps * self.n_total / max(elapsed, 1e-9):.3g} particle-steps/s), "
                 f"{s.n_lost} particles lost, {s.n_dt_min} steps at dt_min, "
                 f"{s.domain.n_migrated} migrations, {s.domain.n_rebalances} re-cuts; "
                 f"final state {self.out / 'final.h5'}")
        self.log.close()

    def progress(self, elapsed, steps, sim_elapsed, t_end):
        s = self.solver
        rate = steps / elapsed if elapsed > 0 else 0.0
        sim_rate = sim_elapsed / elapsed if elapsed > 0 else 0.0
        eta = (t_end - s.time) / sim_rate if sim_rate > 0 else math.inf
        self.log(f"t = {s.time:.4f} / {t_end:g} s  step {s.step_count}  dt {s.dt:.3e} s  "
                 f"{rate:.1f} steps/s  {rate * self.n_total:.3g} particle-steps/s  "
                 f"imbalance {s.domain.imbalance(s.p):.2f} ({s.domain.n_rebalances} "
                 f"re-cuts)  ETA {format_duration(eta)}")


def format_duration(seconds):
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}"
