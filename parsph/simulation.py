"""The run loop: set-up from a case, stepping, output schedules, progress, stop conditions."""
from __future__ import annotations

import contextlib
import json
import math
import os
import time as wallclock
from pathlib import Path

from . import __version__, provenance
from .case_setup import (build_grid, build_motion, build_particles, check_case_inputs,
                         decomposition_refused)
from .lattice import initial_lattice
from .casedoc import to_toml
from .config import case_to_dict
from .derivation import ROUNDING_WARNING, derive, lattice_rounding
from .schema import Case, CaseError
from .counting import carved_by_obstacles
from .diagnostics import Diagnostics, timeseries_variables
from .integrator import RunStopped, Solver
from .io.checkpoint import (CHECKPOINT_DIR, checkpoint_name, prune_checkpoints,
                            write_checkpoint)
from .io.fields import write_collection, write_snapshot
from .io.state import (StateFileError, WriteError, describe_write_error, write_error,
                       write_state, write_text_atomic)
from .io.timeseries import TimeseriesDamaged, TimeseriesWriter
from .inputs import changed_inputs, input_checksums
from .codes import FLUID
from .parallel import make_domain
from .parallel.decomposition import DecompositionError
from .particles import ParticleSet
from .restart import (STOP_NAMES, STOP_NONE, STOP_WALL_BUDGET, StopSignals,
                      case_from_checkpoint, newest_valid_checkpoint)
from .rundir import RunDirError, lock_existing_run, prepare_new_run, restart_command
from .status import FINAL_STATE, at_end, end_written, failed_state_name
from .schemes import scheme_label


def resolved_case_toml(case: Case) -> str:
    d = derive(case)
    doc = case_to_dict(case)
    doc["derived"] = {k: (v if isinstance(v, (bool, int)) else
                          [float(x) for x in v] if isinstance(v, tuple) else float(v))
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
    """OUT/log.txt and stdout, from rank 0 only (`active` False elsewhere). A log file
    that can no longer be written (a full disk) is given up with one warning on stdout;
    the run itself decides what a full disk means for it."""

    def __init__(self, path, echo=True, active=True):
        self.active = active
        self.file = None
        if active:
            try:
                self.file = open(path, "a", buffering=1)
            except OSError as e:
                raise write_error(path, e) from None
        self.echo = echo and active

    def __call__(self, msg):
        if not self.active:
            return
        self.write_file(msg)
        if self.echo:
            print(msg, flush=True)

    def write_file(self, msg):
        if self.file is None:
            return
        try:
            self.file.write(msg + "\n")
        except OSError as e:
            print(f"warning: cannot write {self.file.name} any more "
                  f"({describe_write_error(e)})", flush=True)
            with contextlib.suppress(OSError):
                self.file.close()
            self.file = None

    def close(self):
        if self.file:
            with contextlib.suppress(OSError):
                self.file.close()
            self.file = None


def on_root(domain, fn, catch=(WriteError, RunDirError, StateFileError, CaseError)):
    """fn() on rank 0 (its result there, None elsewhere). An error of the types `catch`
    on rank 0 is raised on every rank, same type and message, so that no rank goes on to
    wait in a collective call for one that stopped."""
    result, error = None, None
    if domain.rank == 0:
        try:
            result = fn()
        except catch as e:
            error = (type(e), str(e))
    shared = domain.first_error(error)
    if shared is not None:
        raise shared[0](shared[1])
    return result


def read_input_checksums(domain, case: Case) -> dict:
    """inputs.input_checksums of the case, read by rank 0 alone and shared: one record
    for the run (a CaseError there is raised on every rank)."""
    return domain.bcast(on_root(domain, lambda: input_checksums(case)))


def check_memory(case: Case, domain) -> None:
    """CaseError (one line: the particle counts, the estimated peak per rank, the memory
    available per rank) on every rank when the case cannot fit in the memory of the
    nodes (parsph.memory_model), from the counts alone: to be called before anything
    large is allocated or any file written. limits.check_memory = false skips it."""
    if not case.limits.check_memory:
        return
    import numba
    from .counting import count_particles
    from .memory_model import available, estimate, shortfall
    counts = count_particles(case)
    on_node = 1
    if domain.size > 1:        # the ranks sharing this node's memory
        from mpi4py import MPI
        node = domain.comm.Split_type(MPI.COMM_TYPE_SHARED)
        on_node = node.Get_size()
        node.Free()
    est = estimate(case, counts, domain.size, numba.get_num_threads())
    # nodes may differ: the first rank that lacks memory stops all of them
    reason = domain.first_error(shortfall(case, counts, est, available(on_node)))
    if reason is not None:
        raise CaseError(reason)


def build_solver(case: Case, domain=None, checkpoint=None):
    """The Solver at t = 0 (each rank builds 1/P of the initial particles: parsph.lattice),
    or continuing from `checkpoint` = (this rank's rows, attrs)."""
    domain = domain or make_domain()
    d = derive(case)
    motion = build_motion(case)
    grid = build_grid(case, d, motion)   # from the case alone, the same bits as from t = 0
    domain.set_grid(grid, case.parallel.decomposition, case.parallel.rebalance_threshold)
    if checkpoint is None:
        if domain.size == 1:
            return Solver(case, d, build_particles(case, d), motion, domain)
        # each rank makes an equal share of the global ids; the first sort cuts the boxes
        # from the work summed over the ranks and migrates (as from a checkpoint's slices)
        lattice = initial_lattice(case)
        n, r, size = lattice.n_total, domain.rank, domain.size
        share = build_particles(case, d, n * r // size, n * (r + 1) // size, lattice)
        try:
            return Solver(case, d, share, motion, domain)
        except DecompositionError as e:
            raise decomposition_refused(case, e) from None
    rows, a = checkpoint
    stored = int(a.get("dim", 2))
    if stored != d.dim or (len(rows["pos"]) and rows["pos"].shape[1] != d.dim):
        raise StateFileError(f"the checkpoint holds a {stored}-D state but the case is "
                             f"{d.dim}-D (tank.shape = {case.tank.shape!r}); the dimension "
                             f"cannot change on restart")
    try:    # (the first sort cuts the boxes from the global work: the same on every rank)
        s = Solver(case, d, ParticleSet(**rows), motion, domain, time=a["time"],
                   step=a["step"], dt=a["dt_next"], rhoref=a["rhoref"], n_lost=a["n_lost"],
                   resumed=True)
    except DecompositionError as e:
        raise decomposition_refused(case, e) from None
    s.n_dt_min = int(a["n_dt_min"])   # (n_fluid_initial is recomputed: fluid + lost)
    s.ppe_iterations_total = int(a.get("ppe_iterations_total", 0))
    return s


class Run:
    """A run from t = 0 (`Run(case, out)`), or continued from a checkpoint
    (`Run.restart(out, overrides)`).

    The output directory is locked for the life of the run (parsph.rundir); a new run
    refuses a directory that holds a run unless `overwrite`. Everything about the case
    that can be wrong (motion file, geometry, probes) is checked before any file is made.
    """

    def __init__(self, case: Case, out_dir, echo=True, resume=None, domain=None,
                 overwrite=False, lock=None, new_timeseries=False):
        self.case = case
        self.out = Path(out_dir)
        domain = domain or make_domain()
        self.root = domain.rank == 0
        self.lock = lock
        check_memory(case, domain)         # before anything of the case is built
        check_case_inputs(case, domain.size, initial=resume is None)
        if resume is None:
            self.lock = on_root(domain, lambda: prepare_new_run(self.out, overwrite,
                                                                  case.case.name))
        try:
            self._start(case, echo, resume, domain, new_timeseries)
        except BaseException:
            self.release()
            raise

    def _start(self, case, echo, resume, domain, new_timeseries):
        if resume is None:
            on_root(domain, lambda: write_text_atomic(self.out / "run.toml",
                                                      resolved_case_toml(case)))
        self.log = on_root(domain, lambda: Logger(self.out / "log.txt", echo=echo)) or \
            Logger(None, active=False)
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
        # one record for the run: rank 0's (a collective attribute write needs the same
        # value on every rank); a rank that differs is named
        stacks = s.domain.allgather(provenance.software_stack())
        self.software = stacks[0]
        self.inputs = read_input_checksums(s.domain, case)
        self.log(f"software: {provenance.describe(self.software)}")
        for line in provenance.rank_differences(stacks):
            self.log(f"warning: {line}")
        if resume and "software" not in resume[2]:
            self.log("note: the checkpoint does not record the software it was written "
                     "with (parsph before software records)")
        elif resume:
            changed = provenance.differences(resume[2]["software"], self.software)
            if changed:
                self.log(f"warning: this restart computes with other software than the "
                         f"checkpoint was written with ({'; '.join(changed)}): the "
                         f"continuation is a valid run, but its bits may differ from an "
                         f"uninterrupted run's")
        for key, given, used in lattice_rounding(case):
            change = (used - given) / given
            level = "warning" if abs(change) > ROUNDING_WARNING else "note"
            self.log(f"{level}: {key} = {given:g} m is not a whole number of particles.dp = "
                     f"{case.particles.dp:g} m; the lattice uses {used:g} m "
                     f"({100 * change:+.2f} %)")
        carved = carved_by_obstacles(case) if not resume else 0
        if carved:
            self.log(f"note: the obstacles overlap the fluid fill and carve {carved} fluid "
                     f"particles out of it ({n_f} of {n_f + carved} remain)")
        per_rank = s.domain.allgather(int((s.p.kind[own] == FLUID).sum()))
        if s.domain.size > 1:
            self.log(f"fluid particles per rank at t = {s.time:g} s: "
                     + " ".join(map(str, per_rank)))
            self.log(s.domain.describe(s.p))
        stored = resume and resume[2].get("probe_windows")
        self.diag = Diagnostics(s, stored)
        if self.diag.windows:
            s.step_probes = self.diag
            if resume and not stored:
                self.log(f"note: the checkpoint holds no probe windows; the windowed probes "
                         f"average from t = {s.time:.6f} s")
        out, ck = case.output, case.checkpoint
        self.ts_schedule = Schedule(out.timeseries_every)
        self.fields_schedule = Schedule(out.fields_every)
        self.ckpt_schedule = Schedule(ck.every_sim_time)
        self.field_index = 0
        self.rows = 0
        self.last_row_time = -math.inf
        self.last_field_time = -math.inf
        if resume:
            r = resume[2]["run"]
            self.ts_schedule.resumed(r["timeseries_every"], r["timeseries_next"], s.time)
            self.fields_schedule.resumed(r["fields_every"], r["fields_next"], s.time)
            self.ckpt_schedule.resumed(r["checkpoint_every"], r["checkpoint_next"], s.time)
            self.field_index = int(r["field_index"])
            self.rows = int(r["rows"])
            self.last_row_time = float(r["last_row_time"])
            self.last_field_time = float(r.get("last_field_time", -math.inf))
        else:
            self.ckpt_schedule.advance(s.time)     # no checkpoint of the initial state
        self.ts = on_root(domain, lambda: self._open_timeseries(resume, new_timeseries))
        self.last_checkpoint_step = s.step_count if resume else -1
        self.last_checkpoint = resume[0] if resume else None

    def _open_timeseries(self, resume, new_timeseries):
        s = self.solver
        attrs = {"case": self.case.case.name, "label": self.label,
                 "code_version": __version__, "derived": json.loads(json.dumps(s.d.__dict__)),
                 "software": self.software}
        path = self.out / "timeseries.h5"
        variables = timeseries_variables(self.case)
        if resume and new_timeseries:
            if path.exists():
                kept = path.with_name(f"timeseries.h5.before-step-{s.step_count}")
                os.replace(path, kept)
                self.log(f"restart --new-timeseries: the old time series is kept as {kept}; "
                         f"the new one starts after t = {s.time:.6f} s")
            self.rows = 0
            return TimeseriesWriter(path, variables, attrs)
        if not resume:
            return TimeseriesWriter(path, variables, attrs)
        try:
            return TimeseriesWriter(path, variables, attrs, resume_rows=self.rows)
        except TimeseriesDamaged as e:
            raise StateFileError(f"{e}: it cannot be continued at the checkpoint's row "
                                 f"{self.rows}; continue with "
                                 f"`{restart_command(self.out, '--new-timeseries')}` (keeps "
                                 f"the old file beside the new one)") from None

    @classmethod
    def restart(cls, out_dir, overrides=(), echo=True, new_timeseries=False,
                accept_changed_inputs=False):
        """Continue the run in `out_dir` from its newest intact checkpoint, on this job's
        rank count; `overrides` may change only what restart.RESTARTABLE_* allow. A
        checkpoint at the run's end whose final outputs were not written (a full disk)
        writes them. An input file whose content changed since the run read it is refused
        unless `accept_changed_inputs` (then logged)."""
        domain = make_domain()
        lock = on_root(domain, lambda: lock_existing_run(out_dir))
        try:
            warnings = []
            say = print if domain.rank == 0 else (lambda *a, **k: None)

            def warn(msg):
                warnings.append(msg)
                say(msg, flush=True)

            path, rows, attrs = newest_valid_checkpoint(out_dir, domain, warn)
            _, case = case_from_checkpoint(attrs, overrides, str(Path(out_dir).resolve()))
            if check_restart_end(case, attrs, out_dir):
                warn(f"note: the checkpoint is at the end of the run (t = "
                     f"{float(attrs['time']):.6f} s, step {int(attrs['step'])}), whose final "
                     f"outputs were not written: this restart writes them")
            if "inputs" not in attrs:
                warn("note: the checkpoint does not record checksums of the run's input "
                     "files (parsph before input records): they cannot be checked")
            else:
                changes = changed_inputs(attrs["inputs"],
                                         read_input_checksums(domain, case))
                if changes and not accept_changed_inputs:
                    raise CaseError(f"{changes[0]}; restore it, or continue with it anyway "
                                    f"(another run than the one started) with "
                                    f"--accept-changed-inputs")
                warnings += [f"warning: --accept-changed-inputs: {c}" for c in changes]
            run = cls(case, out_dir, echo=echo, resume=(path, rows, attrs), domain=domain,
                      lock=lock, new_timeseries=new_timeseries)
        except BaseException:
            if lock is not None:
                lock.release()
            raise
        for msg in warnings:
            if msg.startswith("warning: --accept"):
                run.log(msg)
            else:
                run.log.write_file(msg)
        return run

    def write_outputs(self, final=False):
        """The time-series row and the field snapshot that are due (at the end: those of
        the final state, unless already written at this time)."""
        s = self.solver
        row_due = self.ts_schedule.due(s.time)
        if row_due or (final and s.time > self.last_row_time):
            row = self.diag.row()
            on_root(s.domain, lambda: self.ts.append(s.time, row))
            self.rows += 1
            self.last_row_time = s.time
            if row_due:
                self.ts_schedule.advance(s.time)
        fields_due = self.fields_schedule.due(s.time)
        if fields_due or (final and s.time > self.last_field_time):
            self.write_snapshot()
            if fields_due:
                self.fields_schedule.advance(s.time)
        self.diag.press = None

    def write_snapshot(self):
        """The field snapshot of the current state: its .h5 by every rank together (each
        its share of the rows, in gid order), then its small text files by rank 0."""
        s = self.solver
        layout = write_snapshot(self.out, s.domain, self.field_index, s.time,
                                self.diag.fields(), s.domain.owned(s.p))
        on_root(s.domain, lambda: write_collection(self.out, self.field_index, s.time, layout))
        self.field_index += 1
        self.last_field_time = s.time

    def final_state(self):
        """(the state fields, laid out like the particles: owned and halo rows; the
        attributes of final.h5)."""
        s = self.solver
        return s.p.state(), {
            "time": s.time, "step": s.step_count, "dt_next": s.dt, "rhoref": s.rhoref,
            "n_lost": s.n_lost, "n_fluid_initial": s.n_fluid_initial, "n_dt_min": s.n_dt_min,
            "dim": s.dim, "label": self.label, "code_version": __version__,
            "case_toml": resolved_case_toml(self.case), "ranks": s.domain.size,
            "software": self.software, "inputs": self.inputs,
            "n_migrated": s.domain.n_migrated, "n_rebalances": s.domain.n_rebalances}

    def checkpoint_attrs(self):
        s = self.solver
        return {
            "time": s.time, "step": s.step_count, "dt_next": s.dt, "rhoref": s.rhoref,
            "n_lost": s.n_lost, "n_fluid_initial": s.n_fluid_initial, "n_dt_min": s.n_dt_min,
            "ppe_iterations_total": s.ppe_iterations_total, "dim": s.dim,
            "label": self.label, "code_version": __version__, "ranks": s.domain.size,
            "software": self.software, "inputs": self.inputs,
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
                    "last_row_time": self.last_row_time,
                    "last_field_time": self.last_field_time},
            **({"probe_windows": self.diag.windows.state()} if self.diag.windows else {})}

    def write_checkpoint(self):
        """Checkpoint the state at the end of the current step (collective)."""
        s = self.solver
        if self.last_checkpoint_step == s.step_count:
            return self.last_checkpoint
        # the schedule first: the checkpoint records where it continues
        if self.ckpt_schedule.due(s.time):
            self.ckpt_schedule.advance(s.time)
        path = self.out / CHECKPOINT_DIR / checkpoint_name(s.step_count)
        own = s.domain.owned(s.p)
        rows = {k: v[own] for k, v in s.p.state().items()}
        keep = self.case.checkpoint.keep
        t0 = wallclock.perf_counter()
        # make room first (the newest stays until the new one is in place), then write
        on_root(s.domain, lambda: prune_checkpoints(self.out, max(keep - 1, 1)))
        write_checkpoint(path, s.domain, rows, self.checkpoint_attrs())
        on_root(s.domain, lambda: prune_checkpoints(self.out, keep))
        self.log(f"checkpoint {path} at t = {s.time:.6f} s, step {s.step_count} "
                 f"({wallclock.perf_counter() - t0:.2f} s)")
        self.last_checkpoint_step = s.step_count
        self.last_checkpoint = path
        return path

    def write_failure(self, reason):
        """After a physics stop: the state of the failing step as OUT/failed_<step>.h5
        (checkpoint format, marked not restartable), a field snapshot and the reason in
        log.txt, for `parsph status` and for diagnosis."""
        s = self.solver
        self.log(f"FAILED at t = {s.time:.6f} s, step {s.step_count}: {reason}")
        path = self.out / failed_state_name(s.step_count)
        own = s.domain.owned(s.p)
        attrs = dict(self.checkpoint_attrs(), restartable=0, failure=reason)
        try:
            write_checkpoint(path, s.domain, {k: v[own] for k, v in s.p.state().items()},
                             attrs)
            self.write_snapshot()
            self.log(f"state of the failing step in {path}, field snapshot "
                     f"{self.field_index - 1} in {self.out / 'fields'} (t = {s.time:.6f} s); "
                     f"removed particles have kind 2 (those removed before the last re-sort "
                     f"of the particles are no longer in it)")
        except WriteError as e:
            self.log(f"could not write the failed state: {e}")

    def stop_vote(self, wall_start, last_ckpt_wall):
        """This rank's vote on stopping and on a wall-clock checkpoint, 2 * stop code +
        (checkpoint due), as the step is about to be taken: the step's last reduction
        agrees on it (Solver.step), so the run loop needs no collective of its own."""
        now = wallclock.perf_counter()
        code = self.signals.requested
        budget = self.case.time.wall_budget
        if budget > 0 and now - wall_start >= budget:
            code = max(code, STOP_WALL_BUDGET)
        every = self.case.checkpoint.every_wall_time
        due = int(every > 0 and now - last_ckpt_wall >= every)
        return 2 * code + due

    @staticmethod
    def stop_request(agreed):
        """(stop code, checkpoint due) from the largest vote over the ranks."""
        return agreed // 2, bool(agreed % 2) or agreed // 2 != STOP_NONE

    def run(self, t_end=None, signals=None):
        """Step to t_end (or max_steps); returns the stop code (0 = reached the end).
        `signals`: a StopSignals the caller installed for the whole process (the CLI);
        by default the handlers are installed for the run loop only. A physics stop
        (RunStopped) writes the failed state first; a failed write (WriteError) stops
        every rank; both are raised on to the caller."""
        try:
            return self._run(t_end, signals)
        except RunStopped as e:
            self.write_failure(str(e))
            raise
        except WriteError as e:
            s = self.solver
            steps = s.step_count - self.step0
            self.log(f"STOPPED at t = {s.time:.6f} s, step {s.step_count}: {e}; {steps} steps "
                     f"in {wallclock.perf_counter() - self.wall0:.1f} s; the newest checkpoint "
                     f"is {self.last_checkpoint}; continue with: {restart_command(self.out)}")
            raise
        finally:
            self.close()

    def _run(self, t_end, signals):
        s = self.solver
        t_end = self.case.time.t_end if t_end is None else t_end
        max_steps = self.case.time.max_steps
        self.step0, self.wall0 = s.step_count, wallclock.perf_counter()   # for a STOPPED line
        self.write_outputs()
        every = self.case.output.progress_every
        start = last = last_ckpt = wallclock.perf_counter()
        step0, t_start, n_logged_lost = s.step_count, s.time, 0
        stop = STOP_NONE
        scope = contextlib.nullcontext(signals) if signals is not None else StopSignals()
        with scope as self.signals:
            try:
                while s.time < t_end and not (max_steps and s.step_count >= max_steps):
                    agreed = s.step(self.stop_vote(start, last_ckpt))
                    self.write_outputs()
                    for line in s.lost_log[n_logged_lost:]:
                        self.log(line)
                    n_logged_lost = len(s.lost_log)
                    now = wallclock.perf_counter()
                    if now - last >= every:
                        last = now
                        self.progress(now - start, s.step_count - step0, s.time - t_start,
                                      t_end)
                    stop, wall_due = self.stop_request(agreed)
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
                     f"with: {restart_command(self.out)}")
            return stop
        if self.case.checkpoint.at_end:
            self.write_checkpoint()
        self.write_outputs(final=True)
        fields, attrs = self.final_state()
        write_state(self.out / FINAL_STATE, fields, attrs, s.domain, s.domain.owned(s.p))
        ended = (f"t = {s.time:.6f} s" if s.time >= t_end else
                 f"time.max_steps = {max_steps} reached at t = {s.time:.6f} s < t_end = "
                 f"{t_end:g} s (continue with: "
                 f"{restart_command(self.out, '--set', 'time.max_steps=0')})")
        self.log(f"done: {ended}, {rate}, "
                 f"{s.n_lost} particles lost, {s.n_dt_min} steps at dt_min, "
                 f"{s.domain.n_migrated} migrations, {s.domain.n_rebalances} re-cuts; "
                 f"final state {self.out / FINAL_STATE}")
        return STOP_NONE

    def close(self):
        if getattr(self, "ts", None) is not None:
            with contextlib.suppress(WriteError):
                self.ts.close()
            self.ts = None
        if getattr(self, "log", None) is not None:
            self.log.close()
        self.release()

    def release(self):
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def progress(self, elapsed, steps, sim_elapsed, t_end):
        s = self.solver
        rate = steps / elapsed if elapsed > 0 else 0.0
        sim_rate = sim_elapsed / elapsed if elapsed > 0 else 0.0
        eta = (t_end - s.time) / sim_rate if sim_rate > 0 else math.inf
        self.log(f"t = {s.time:.4f} / {t_end:g} s  step {s.step_count}  dt {s.dt:.3e} s  "
                 f"{rate:.1f} steps/s  {rate * self.n_total:.3g} particle-steps/s  "
                 f"work imbalance {s.domain.imbalance(s.p):.2f} ({s.domain.n_rebalances} "
                 f"re-cuts)  ETA {format_duration(eta)}")


def check_restart_end(case: Case, attrs, out_dir) -> bool:
    """Whether a restart from a checkpoint (`attrs`) is to write the end outputs only:
    the checkpoint is at the end the (possibly overridden) case asks for, and the final
    state of that end is missing. CaseError when it would do nothing at all."""
    t, step = float(attrs["time"]), int(attrs["step"])
    t_end, max_steps = case.time.t_end, case.time.max_steps
    if not at_end(t_end, max_steps, t, step):
        return False
    if not end_written(out_dir, step):
        return True
    if t_end <= t:
        raise CaseError(f"time.t_end = {t_end:g} s: the checkpoint is at t = {t:.6f} s "
                        f"already; give a later --t-end to continue")
    raise CaseError(f"time.max_steps = {max_steps}: the checkpoint is at step {step} "
                    f"already; give --set time.max_steps=0 (no limit) or a larger one")


def format_duration(seconds):
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}"
