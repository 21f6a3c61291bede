"""What a careless or unlucky user does to a run, each fault injected for real and the
outcome asserted: a disk that fills during a checkpoint, time-series or field
write, a reused or live output directory, a physics blow-up, a damaged time series or
checkpoint, signals, bad probes and motion files, an unwritable output directory.

Case: runs/demo.toml (SPHERIC Test 10 at dp = 7.5 mm, 1440 fluid + 1568 wall particles).
The processes are waited on for as long as they make progress (tests/faults.py), never
against a wall-clock deadline.
"""
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import socket
from pathlib import Path

import h5py
import numpy as np
import pytest
from faults import (Launched, fill, mount_tmpfs, serial_command, serial_env, umount)
from mpitools import RUNS, assert_identical, assert_timeseries_match, mpi_env, parsph_command

from parsph.analysis import open_run
from parsph.config import load_case
from parsph.diagnostics import timeseries_variables
from parsph.io.checkpoint import checkpoint_header, list_checkpoints, read_checkpoint
from parsph.io.fields import read_index
from parsph.io.timeseries import room_for_a_row
from parsph.parallel import SerialDomain
from parsph.runlog import read_pieces

DEMO = RUNS / "demo.toml"
QUIET = ["output.progress_every=1e9"]
FULL_DISK = ["checkpoint.every_sim_time=0.02", "checkpoint.keep=50",
             "output.fields_every=0.0"]
# the end of the runs that are interrupted and continued, and of their reference: three
# checkpoint intervals (a full disk strikes at the second checkpoint or earlier)
T_END = "0.06"


def command(n, *args):
    """`parsph args` on one process (no MPI at all) or under mpiexec on n ranks."""
    return serial_command(*args) if n == 1 else parsph_command(n, *args)


def env_for(n):
    return serial_env() if n == 1 else mpi_env()


def sets(overrides):
    return [x for o in overrides for x in ("--set", o)]


def launch(n, work, out, *args):
    return Launched(command(n, *args), work, log=out / "log.txt", env=env_for(n))


def run_to_end(n, work, out, *args):
    job = launch(n, work, out, *args)
    return job.wait(), job


def one_error_line(job, *needles):
    lines = job.parsph_lines()
    assert len(lines) == 1, job.stderr()
    assert "Traceback" not in job.stderr(), job.stderr()
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def small_disk(tmp_path):
    disk = mount_tmpfs(tmp_path / "disk", "16m")
    yield disk
    umount(disk)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """reference(extra): runs/demo.toml with the overrides `extra` to T_END in one go
    on one rank, with the full-disk tests' checkpoint schedule: what every interrupted and
    continued run below must equal (made once per `extra`)."""
    made = {}

    def get(extra):
        key = tuple(extra)
        if key not in made:
            base = tmp_path_factory.mktemp("reference")
            out = base / "out"
            code, job = run_to_end(1, base, out, "run", DEMO, "-o", out, "--t-end", T_END,
                                   *sets(QUIET + FULL_DISK + list(extra)))
            assert code == 0, job.stderr()
            made[key] = out
        return made[key]
    return get


# ------------------------------------------------------------------------------------------
# 1. a full disk: every rank stops within a step, one line, the newest checkpoint intact
# ------------------------------------------------------------------------------------------

# the room the time-series writer asks for before a row, and what a checkpoint takes (the
# size of the first one: a checkpoint file is as large as the space reserved for it)
ROW_ROOM = room_for_a_row(len(timeseries_variables(load_case(DEMO))))
# the checkpoint case needs a checkpoint larger than the room of a row (the demo's own, 3008
# particles, is 0.40 MB against 0.41 MB): the demo at dp = 5 mm (6,750 particles)
FINER = ["particles.dp=0.005"]
FULL_DISK_CASES = {
    # what fills the disk: (overrides, bytes left free once the first checkpoint is written,
    # given that checkpoint's size; the file that cannot be written)
    "checkpoint": (FINER, lambda ckpt: (ckpt + ROW_ROOM) // 2, r"checkpoints/ckpt_\d{9}\.h5"),
    "timeseries": ([], lambda ckpt: ROW_ROOM // 2, r"timeseries\.h5"),
    "fields": (["output.timeseries_every=1.0", "output.fields_every=0.005"],
               lambda ckpt: 100_000, r"fields/fields_\d{6}\.h5"),
}


@pytest.mark.parametrize("what, n", [("checkpoint", 1), ("checkpoint", 2),
                                     ("timeseries", 1), ("timeseries", 2), ("fields", 2)])
def test_a_full_disk_stops_every_rank_cleanly(what, n, small_disk, tmp_path, reference):
    extra, leave, victim = FULL_DISK_CASES[what]
    out = small_disk / "out"
    job = launch(n, tmp_path, out, "run", DEMO, "-o", out, "--t-end", T_END,
                 *sets(QUIET + FULL_DISK + extra))
    try:
        job.wait_for_log("checkpoint ")       # the first checkpoint is in place
        job.pause()
        (_, first), = list_checkpoints(out)
        left = leave(os.path.getsize(first))
        if what == "checkpoint":    # room for rows, not for the next checkpoint
            assert ROW_ROOM < left < os.path.getsize(first)
        filler = fill(small_disk, left)
        job.resume()
        code = job.wait()
    finally:
        job.kill()
    assert code == 4, job.stderr()
    line = one_error_line(job, "No space left on device")
    assert re.search(f"parsph: run stopped: cannot write {out}/{victim}: ", line), line
    stop = re.search(r"^STOPPED at t = (\S+) s, step (\d+): cannot write ",
                     (out / "log.txt").read_text(), re.M)
    assert stop
    # `status --pieces` ends the piece where it stopped, not at its last progress line
    piece, = read_pieces(out)
    assert (piece.step_end, piece.t_end) == (int(stop[2]), float(stop[1]))
    assert piece.ended.startswith("stopped: cannot write") and piece.wall is not None
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 1
    assert status.stdout().startswith(f"stopped: disk full at t = {stop[1]} s, step {stop[2]} ")
    # the checkpoint written before is intact, nothing half-written is left
    assert [p for _, p in list_checkpoints(out)] == [first]
    read_checkpoint(first, SerialDomain(None))
    leftovers = [p.name for p in out.rglob("*") if ".tmp" in p.name or "reserve" in p.name]
    assert leftovers == []
    # with room again, the run continues from it to the uninterrupted run, bit for bit
    filler.unlink()
    code, job = run_to_end(n, tmp_path, out, "restart", out)
    assert code == 0, job.stderr()
    same = reference(FINER if what == "checkpoint" else [])
    assert_identical(same, out)
    if what != "fields":
        assert_timeseries_match(same, out)


# ------------------------------------------------------------------------------------------
# 2. output directories: a run is never overwritten by accident, a live run is locked
# ------------------------------------------------------------------------------------------

def test_a_directory_that_holds_a_run_is_refused_unless_overwrite(tmp_path):
    out = tmp_path / "out"
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out,
                           *sets(QUIET + ["time.max_steps=40"]))
    assert code == 0, job.stderr()
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out,
                           *sets(QUIET + ["time.max_steps=20"]))
    assert code == 2
    one_error_line(job, "holds a run already", "--overwrite", "parsph restart")
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before                   # not one byte of the old run changed
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out, "--overwrite",
                           *sets(QUIET + ["time.max_steps=20"]))
    assert code == 0, job.stderr()
    assert [s for s, _ in list_checkpoints(out)] == [20]     # the old ones are gone
    assert (out / "log.txt").read_text().count("start:") == 1
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 5 and "step 20," in status.stdout()     # at time.max_steps


def test_a_live_run_locks_its_directory(tmp_path):
    out = tmp_path / "out"
    live = launch(1, tmp_path, out, "run", DEMO, "-o", out, "--t-end", "100",
                  *sets(["output.progress_every=0.5"]))
    try:
        live.wait_for_log("ETA")             # stepping
        for args in (["run", DEMO, "-o", out], ["run", DEMO, "-o", out, "--overwrite"],
                     ["restart", out]):
            code, job = run_to_end(1, tmp_path, out, *args)
            assert code == 2
            one_error_line(job, "in use by a running parsph",
                           f"pid {live.proc.pid} on host {socket.gethostname()}")
        live.proc.send_signal(signal.SIGTERM)
        assert live.wait() == 0, live.stderr()
    finally:
        live.kill()
    (step, _), = list_checkpoints(out)
    code, job = run_to_end(1, tmp_path, out, "restart", out,
                           *sets([f"time.max_steps={step + 10}"]))   # unlocked again
    assert code == 0, job.stderr()


def test_two_runs_started_together_into_one_directory(tmp_path):
    out = tmp_path / "out"
    jobs = [launch(1, tmp_path, out, "run", DEMO, "-o", out,
                   *sets(QUIET + ["time.max_steps=30"])) for _ in range(2)]
    try:
        codes = sorted(j.wait() for j in jobs)
    finally:
        for j in jobs:
            j.kill()
    assert codes == [0, 2], [j.stderr() for j in jobs]
    loser = next(j for j in jobs if j.proc.returncode == 2)
    assert re.search("in use by a running parsph|holds a run already",
                     loser.parsph_lines()[0])
    assert (out / "log.txt").read_text().count("start:") == 1


# ------------------------------------------------------------------------------------------
# 3. + 5. a physics stop: the same step on any rank count, a failed state to look at
# ------------------------------------------------------------------------------------------

# a time step far above the stability bound (time.cfl is refused above it; dt_min is not):
# the flow blows up within a few steps
BLOW_UP = ["limits.max_lost_fraction=0.0135", "time.dt_min_coef=2", "limits.max_dt_min_steps=0"]


@pytest.fixture(scope="module")
def blow_ups(tmp_path_factory):
    base = tmp_path_factory.mktemp("blowup")
    runs = {}
    for n in (1, 2):
        out = base / f"n{n}"
        code, job = run_to_end(n, base, out, "run", DEMO, "-o", out, *sets(QUIET + BLOW_UP))
        runs[n] = (code, job, out)
    return runs


@pytest.mark.parametrize("n", [1, 2])
def test_lost_particle_limit_is_the_same_on_any_rank_count(blow_ups, n):
    code, job, out = blow_ups[n]
    assert code == 3, job.stderr()
    # halo copies are not counted: 1440 fluid particles on every rank count
    one_error_line(job, "run stopped: 1249 of 1440 fluid particles lost (86.74 %)",
                   "limits.max_lost_fraction = 0.0135")
    assert "FAILED at t = 0.021986 s, step 14:" in (out / "log.txt").read_text()


def test_a_physics_stop_leaves_a_failed_state_and_status_says_so(blow_ups, tmp_path):
    states = {}
    for n, (_, _, out) in blow_ups.items():
        path = out / "failed_000000014.h5"
        a = checkpoint_header(path)
        assert a["restartable"] == 0 and a["step"] == 14
        assert a["failure"].startswith("1249 of 1440 fluid particles lost")
        rows, _ = read_checkpoint(path, SerialDomain(None))    # the checkpoint format
        order = np.argsort(rows["gid"])
        states[n] = {k: v[order] for k, v in rows.items()}
        # the removed particles: kind 2 until the next re-sort drops them from the state
        assert int((rows["kind"] == 2).sum()) + (3008 - len(rows["gid"])) == 1249
        assert int((rows["kind"] == 2).sum()) > 1000           # most in the failing steps
        assert read_index(out)[-1]["time"] == a["time"]        # a field snapshot of it
        assert list_checkpoints(out) == []                     # restart cannot pick it
        status = Launched(serial_command("status", out), tmp_path, env=serial_env())
        assert status.wait() == 3
        assert status.stdout().startswith("failed at t = 0.021986 s, step 14: 1249 of 1440")
    for name in states[1]:
        assert np.array_equal(states[1][name], states[2][name]), name


def test_a_collapsed_time_step_is_a_physics_stop(tmp_path):
    out = tmp_path / "out"
    # dt_min above the CFL step: every step is taken at dt_min, counted as a collapse
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out,
                           *sets(QUIET + ["time.dt_min_coef=0.5", "limits.max_dt_min_steps=5",
                                          "time.cfl=0.1"]))
    assert code == 3, job.stderr()
    one_error_line(job, "the time step collapsed", "in 6 steps, more than "
                   "limits.max_dt_min_steps = 5")
    (path,) = out.glob("failed_*.h5")
    # counted once a step (limits.max_dt_min_steps counts steps): the 6th step stops
    assert checkpoint_header(path)["n_dt_min"] == 6 and path.name == "failed_000000006.h5"


# ------------------------------------------------------------------------------------------
# 6. a damaged time series, 7. status checks what restart checks
# ------------------------------------------------------------------------------------------

@pytest.fixture
def stopped_run(tmp_path):
    """The reference case stopped at step 250 (checkpoints at steps 128 and 250)."""
    out = tmp_path / "out"
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out, "--t-end", T_END,
                           *sets(QUIET + FULL_DISK + ["time.max_steps=250"]))
    assert code == 0, job.stderr()
    return out


def restart(tmp_path, out, *args):
    """`parsph restart out`, lifting the stopped run's step limit (args may set another)."""
    return run_to_end(1, tmp_path, out, "restart", out, *sets(["time.max_steps=0"]), *args)


@pytest.mark.parametrize("damage", ["no variables attribute", "no format attribute"])
def test_a_damaged_timeseries_is_rebuilt_from_its_rows(damage, stopped_run, tmp_path,
                                                       reference):
    out = stopped_run
    with h5py.File(out / "timeseries.h5", "r+") as f:
        del f.attrs["variables" if "variables" in damage else "format"]
    code, job = restart(tmp_path, out)
    assert code == 0, job.stderr()
    assert_identical(reference([]), out)
    assert_timeseries_match(reference([]), out)


@pytest.mark.parametrize("damage", ["missing", "unreadable", "too short"])
def test_a_lost_timeseries_says_how_to_continue(damage, stopped_run, tmp_path, reference):
    out = stopped_run
    ts = out / "timeseries.h5"
    if damage == "missing":
        ts.unlink()
    elif damage == "unreadable":
        data = bytearray(ts.read_bytes())
        data[:8] = b"NOT HDF5"              # the superblock signature
        ts.write_bytes(bytes(data))
    else:
        with h5py.File(ts, "r+") as f:
            for name in f:
                f[name].resize((3,))
    code, job = restart(tmp_path, out)
    assert code == 2
    one_error_line(job, "timeseries.h5", f"parsph restart {out} --new-timeseries")
    code, job = restart(tmp_path, out, "--new-timeseries")
    assert code == 0, job.stderr()
    assert_identical(reference([]), out)
    kept = list(out.glob("timeseries.h5.before-step-250"))
    assert len(kept) == (0 if damage == "missing" else 1)
    ref, new = open_run(reference([])), open_run(out)
    t_ckpt = checkpoint_header(out / "checkpoints" / "ckpt_000000250.h5")["time"]
    later = ref.time.values > t_ckpt
    assert np.array_equal(new.time.values, ref.time.values[later])
    for v in ref.data_vars:
        assert np.array_equal(new[v].values, ref[v].values[later]), v


def flip_a_bit(path):
    with h5py.File(path) as f:
        offset = f["particles/vel"].id.get_offset()
    with open(path, "r+b") as f:
        f.seek(offset + 800)
        byte = f.read(1)
        f.seek(offset + 800)
        f.write(bytes([byte[0] ^ 0x10]))


def test_status_verifies_checksums(stopped_run, tmp_path):
    out = stopped_run
    newest, older = [p for _, p in list_checkpoints(out)]
    flip_a_bit(newest)
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 5                # its final.h5 is intact: at time.max_steps
    assert f"newest checkpoint {older}" in status.stdout()
    flip_a_bit(older)
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 2
    assert "no intact checkpoint" in status.stderr()


# ------------------------------------------------------------------------------------------
# 8. the smaller ones
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGHUP])
def test_sigint_and_sighup_stop_like_sigterm(sig, tmp_path):
    out = tmp_path / "out"
    job = launch(1, tmp_path, out, "run", DEMO, "-o", out,
                 *sets(["output.progress_every=0.5"]))
    try:
        job.wait_for_log("ETA")
        job.proc.send_signal(sig)
        code = job.wait()
    finally:
        job.kill()
    assert code == 0, job.stderr()
    assert f"stopped on {sig.name}" in (out / "log.txt").read_text()
    (_, path), = list_checkpoints(out)
    read_checkpoint(path, SerialDomain(None))
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 1


def write_case(tmp_path, text):
    path = tmp_path / "case.toml"
    path.write_text(DEMO.read_text().replace('file = "data/', f'file = "{DEMO.parent}/data/')
                    + text)
    return path


# the item appended to demo.toml's probes or gauges: its index in the error
DEMO_TEXT = DEMO.read_text()
N_PROBES, N_GAUGES = DEMO_TEXT.count("[[probes]]"), DEMO_TEXT.count("[[gauges]]")


@pytest.mark.parametrize("where, text, needle", [
    ("probe", '[[probes]]\nname = "outside"\nx = 0.5\nz = 0.1\n',
     f"probes[{N_PROBES}] (outside): (0.5, 0.1) m is outside the tank"),
    ("gauge", '[[gauges]]\nname = "beyond"\nx = -0.46\n',
     f"gauges[{N_GAUGES}] (beyond): x = -0.46 m is outside the tank"),
])
def test_a_probe_or_gauge_outside_the_tank_is_refused(where, text, needle, tmp_path):
    case = write_case(tmp_path, text)
    out = tmp_path / "out"
    code, job = run_to_end(1, tmp_path, out, "run", case, "-o", out)
    assert code == 2
    one_error_line(job, needle)
    assert not out.exists()


def test_a_bad_motion_file_creates_nothing(tmp_path):
    table = tmp_path / "motion.dat"
    table.write_text("0.0 0.0\n0.1 nonsense\n")
    case = write_case(tmp_path, "")
    case.write_text(case.read_text().replace(f'{DEMO.parent}/data/SPHERIC10_roll_motion.dat',
                                             str(table)))
    out = tmp_path / "out"
    code, job = run_to_end(1, tmp_path, out, "run", case, "-o", out)
    assert code == 2
    one_error_line(job, "motion.roll_table.file")
    assert not out.exists()


def test_an_unwritable_output_directory_is_one_line(tmp_path):
    ro = mount_tmpfs(tmp_path / "ro", "1m", readonly=True)
    try:
        for out, needle in ((ro / "out", "cannot create the output directory"),
                            (ro, "cannot write there")):
            code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out)
            assert code == 2
            one_error_line(job, f"-o {out}: {needle}", "Read-only file system")
    finally:
        umount(ro)


def test_more_ranks_than_slabs_is_refused_before_any_file(tmp_path):
    out = tmp_path / "out"
    # dp = 0.2 m: the hydrostatic tank's grid has 5 cell columns, one slab each at least
    code, job = run_to_end(6, tmp_path, out, "run", RUNS / "hydrostatic.toml", "-o", out,
                           "--set", "particles.dp=0.2",
                           "--set", 'parallel.decomposition="slabs"')
    assert code == 2, job.stderr()
    one_error_line(job, "parallel.decomposition = 'slabs': 6 ranks but the grid has only 5 "
                        "cell columns along x")
    assert not out.exists()


def test_a_bare_word_is_a_string_only_for_string_keys(tmp_path):
    info = Launched(serial_command("info", DEMO, "--set", "scheme.divergence=vem"), tmp_path,
                    env=serial_env())
    assert info.wait() == 0 and 'divergence = "vem"' in info.stdout()
    for override in ("time.cfl=fast", "scheme.hpdc=yes", "physics.gravity=0,-9.81"):
        job = Launched(serial_command("info", DEMO, "--set", override), tmp_path,
                       env=serial_env())
        assert job.wait() == 2
        one_error_line(job, override.split("=")[0], "is not a valid value")


def test_max_steps_is_not_called_finished_and_a_past_t_end_is_refused(tmp_path):
    out = tmp_path / "out"
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out,
                           *sets(QUIET + ["time.max_steps=30"]))
    assert code == 0, job.stderr()
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 5      # not 0: it can be continued
    assert status.stdout().startswith("stopped at time.max_steps = 30 before t_end")
    assert f"parsph restart {out} --set time.max_steps=0" in status.stdout()
    for args, key in ((["--t-end", "0.001"], "time.t_end"),
                      (["--set", "time.max_steps=30"], "time.max_steps")):
        code, job = run_to_end(1, tmp_path, out, "restart", out, *args)
        assert code == 2
        one_error_line(job, key, "already")


def test_a_restart_writes_the_checkpoints_of_the_uninterrupted_run(stopped_run, tmp_path):
    out = stopped_run
    (out / "checkpoints" / "ckpt_000000250.h5").unlink()   # continue from a scheduled one
    code, job = restart(tmp_path, out, "--set", "time.max_steps=350")
    assert code == 0, job.stderr()
    steps = sorted(s for s, _ in list_checkpoints(out))
    assert steps == [128, 255, 350]     # every 0.02 s, then at the end; none extra


def test_the_final_snapshot_is_written_once(tmp_path):
    out = tmp_path / "out"
    # the last step reaches t_end = 0.01 s, where a snapshot is due anyway
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out, "--t-end", "0.01",
                           *sets(QUIET + ["output.fields_every=0.005"]))
    assert code == 0, job.stderr()
    times = [e["time"] for e in read_index(out)]
    assert len(times) == 3 and np.all(np.diff(times) > 0), times
    xmf = (out / "fields" / "fields.xmf").read_text()
    assert xmf.count("xi:include") == 3


# ------------------------------------------------------------------------------------------
# 9. --overwrite never deletes a user's file, a full disk at the end stays
#    resumable, a changed input is refused on restart, status says what is going on
# ------------------------------------------------------------------------------------------

def tree(root):
    """{relative path: bytes (files) or None (directories, links)} of everything below."""
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() and not p.is_symlink()
                                       else None) for p in sorted(Path(root).rglob("*"))}


def users_files(d):
    """A user's files in d: a log.txt of their own (one of the names a run writes), a
    thesis beside it and a paper below."""
    (d / "papers").mkdir(parents=True)
    (d / "log.txt").write_text("my lab notes\n")
    (d / "thesis.tex").write_text("\\chapter{Sloshing}\n")
    (d / "papers" / "a.pdf").write_bytes(b"%PDF-1.4 ...")


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_a_directory_of_the_users_files_is_refused_and_left_alone(overwrite, tmp_path):
    d = tmp_path / "d"
    users_files(d)
    before = tree(d)
    code, job = run_to_end(1, tmp_path, d / "x", "run", DEMO, "-o", d, *overwrite,
                           *sets(QUIET + ["time.max_steps=3"]))
    assert code == 2
    one_error_line(job, "files that parsph did not write", "log.txt", "papers/",
                   "thesis.tex", "not a parsph run directory")
    assert tree(d) == before        # not a byte changed, not even a lock file added
    # restart and status: not a run, nothing left behind either
    code, job = run_to_end(1, tmp_path, d / "x", "restart", d)
    assert code == 2
    one_error_line(job, "not a parsph run directory")
    status = Launched(serial_command("status", d), tmp_path, env=serial_env())
    assert status.wait() == 2 and "not a parsph run directory" in status.stderr()
    assert tree(d) == before


@pytest.fixture
def small_run(tmp_path):
    """runs/demo.toml for 20 steps into tmp_path/out (a run directory with a checkpoint,
    a snapshot, a time series and a final state)."""
    out = tmp_path / "out"
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out,
                           *sets(QUIET + ["time.max_steps=20"]))
    assert code == 0, job.stderr()
    return out


def test_overwrite_refuses_a_run_directory_with_foreign_files_beside_and_below(small_run,
                                                                              tmp_path):
    out = small_run
    marker = json.loads((out / ".parsph-run").read_text())
    assert marker["format"] == "parsph-run-directory" and marker["case"] == "demo"
    (out / "notes.txt").write_text("what I saw")                   # beside
    (out / "checkpoints" / "keep.txt").write_text("keep me")       # below
    (out / "fields" / "mine").mkdir()
    (out / "fields" / "mine" / "view.pvsm").write_text("<ParaView/>")
    (out / "scratch").symlink_to(tmp_path)          # a link: parsph removes no link
    before = tree(out)
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out, "--overwrite",
                           *sets(QUIET + ["time.max_steps=10"]))
    assert code == 2
    one_error_line(job, "holds a run and files that parsph did not write",
                   "checkpoints/keep.txt", "fields/mine/", "notes.txt", "scratch")
    assert tree(out) == before
    # without them --overwrite replaces the run, and only parsph's files were there
    for p in ("notes.txt", "checkpoints/keep.txt", "fields/mine/view.pvsm", "scratch"):
        (out / p).unlink()
    (out / "fields" / "mine").rmdir()
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out, "--overwrite",
                           *sets(QUIET + ["time.max_steps=10"]))
    assert code == 0, job.stderr()
    assert [s for s, _ in list_checkpoints(out)] == [10]
    assert json.loads((out / ".parsph-run").read_text())["run_id"] != marker["run_id"]


def test_clear_run_removes_only_parsphs_files(small_run):
    """Even called on a directory with foreign files (the CLI refuses those first)."""
    from parsph.rundir import clear_run, scan
    out = small_run
    (out / "notes.txt").write_text("mine")
    (out / "fields" / "fields_000000.h5.orig").write_text("my copy")
    (out / "checkpoints" / "old").mkdir()
    own, foreign = scan(out)
    assert foreign == ["checkpoints/old/", "fields/fields_000000.h5.orig", "notes.txt"]
    removed = clear_run(out)
    # the folders stay: they hold the user's files
    assert set(removed) == set(own) - {".parsph.lock", "checkpoints/", "fields/"}
    left = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    assert left == [".parsph.lock", "checkpoints", "checkpoints/old", "fields",
                    "fields/fields_000000.h5.orig", "notes.txt"]


def test_a_slurm_chains_log_alone_does_not_make_a_directory_foreign(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "chain.log").write_text("job 1 (resubmission 0/200): starting\n")
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out,
                           *sets(QUIET + ["time.max_steps=3"]))
    assert code == 0, job.stderr()
    assert (out / "chain.log").read_text().startswith("job 1")


# the end of a run on a full disk: the at-end checkpoint fits, its final state does not
END_FULL = ["checkpoint.keep=1", "checkpoint.every_sim_time=0.02", "output.fields_every=0.0"]
END_T = "0.1"


def test_a_full_disk_at_the_end_stays_resumable(small_disk, tmp_path):
    # the uninterrupted run, on a file system like the one that fills (tmpfs rounds
    # files up to whole pages): what it holds at the end
    ref_disk = mount_tmpfs(tmp_path / "ref-disk", "16m")
    try:
        empty = used_bytes(ref_disk)
        ref = ref_disk / "ref"
        code, job = run_to_end(3, tmp_path, ref, "run", DEMO, "-o", ref, "--t-end", END_T,
                               *sets(QUIET + END_FULL))
        assert code == 0, job.stderr()
        used_end = used_bytes(ref_disk) - empty
        (ckpt_step, ckpt), = list_checkpoints(ref)
        (snapshot,) = [os.path.getsize(p) for p in (ref / "fields").glob("fields_*.h5")]
        final = os.path.getsize(ref / "final.h5")
        # just before its final outputs, the disk holds all but the final snapshot and
        # final.h5, and while the at-end checkpoint is written, the one before it too:
        # room for the run between used_end - snapshot - final + checkpoint and used_end
        margin = (snapshot + final - os.path.getsize(ckpt)) // 2
        assert margin > 64 * 1024, (snapshot, final, os.path.getsize(ckpt))
        _full_disk_at_the_end(small_disk, tmp_path, ref, used_end - margin, ckpt_step)
    finally:
        umount(ref_disk)


def used_bytes(path):
    st = os.statvfs(path)
    return (st.f_blocks - st.f_bfree) * st.f_frsize


def _full_disk_at_the_end(small_disk, tmp_path, ref, room, ckpt_step):
    out = small_disk / "out"
    fill(small_disk, room)
    code, job = run_to_end(3, tmp_path, out, "run", DEMO, "-o", out, "--t-end", END_T,
                           *sets(QUIET + END_FULL))
    assert code == 4, job.stderr()
    one_error_line(job, f"cannot write {out}/final.h5: No space left on device")
    assert not (out / "final.h5").exists()
    (step, _), = list_checkpoints(out)
    assert step == ckpt_step                           # the at-end checkpoint is there
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 1                           # not "finished"
    assert status.stdout().startswith("stopped: disk full (cannot write ")
    assert "before its final state was written" in status.stdout()
    (small_disk / "filler").unlink()
    code, job = run_to_end(3, tmp_path, out, "restart", out)
    assert code == 0, job.stderr()
    assert "this restart writes them" in (out / "log.txt").read_text()
    assert_identical(ref, out)
    assert_timeseries_match(ref, out)
    assert [e["time"] for e in read_index(out)] == [e["time"] for e in read_index(ref)]
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 0 and status.stdout().startswith("finished: ")


def test_a_changed_input_file_is_refused_on_restart(tmp_path):
    table = tmp_path / "roll.dat"
    shutil.copy(RUNS / "data" / "SPHERIC10_roll_motion.dat", table)
    out = tmp_path / "out"
    case = QUIET + [f'motion.roll_table.file="{table}"']
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out,
                           *sets(case + ["time.max_steps=20"]))
    assert code == 0, job.stderr()
    recorded = h5py.File(out / "final.h5").attrs["inputs_json"]
    assert hashlib.sha256(table.read_bytes()).hexdigest() in recorded
    original = table.read_bytes()
    lines = original.decode().splitlines(keepends=True)
    edited = next(i for i, l in enumerate(lines) if l.strip() and l.split()[0][0].isdigit())
    cols = lines[edited].split()
    lines[edited] = " ".join([cols[0], str(float(cols[1]) + 0.5), *cols[2:]]) + "\n"
    table.write_text("".join(lines))
    log_before = (out / "log.txt").read_text()
    code, job = run_to_end(1, tmp_path, out, "restart", out,
                           *sets(["time.max_steps=30"]))
    assert code == 2
    one_error_line(job, "motion.roll_table.file", str(table), "has changed since the run "
                   "read it", "--accept-changed-inputs")
    assert (out / "log.txt").read_text() == log_before       # refused before it began
    code, job = run_to_end(1, tmp_path, out, "restart", out, "--accept-changed-inputs",
                           *sets(["time.max_steps=30"]))
    assert code == 0, job.stderr()
    assert "warning: --accept-changed-inputs: motion.roll_table.file" in \
        (out / "log.txt").read_text()
    # the new record is the file as it is now: restored, it is a change again
    table.write_bytes(original)
    code, job = run_to_end(1, tmp_path, out, "restart", out, *sets(["time.max_steps=40"]))
    assert code == 2
    one_error_line(job, "motion.roll_table.file", "has changed")


def test_status_of_a_live_run_a_missing_directory_and_a_killed_start(tmp_path):
    missing = Launched(serial_command("status", tmp_path / "nowhere"), tmp_path,
                       env=serial_env())
    assert missing.wait() == 2 and "no such directory" in missing.stderr()
    out = tmp_path / "out"
    live = launch(1, tmp_path, out, "run", DEMO, "-o", out, "--t-end", "100",
                  *sets(["output.progress_every=0.5", "checkpoint.every_sim_time=0"]))
    try:
        live.wait_for_log("ETA")
        status = Launched(serial_command("status", out), tmp_path, env=serial_env())
        assert status.wait() == 4
        line = status.stdout()
        assert line.startswith(f"running: pid {live.proc.pid} on host "
                               f"{socket.gethostname()}, parsph run since "), line
        assert re.search(r", at t = \S+ s, step \d+ by its log$", line.strip()), line
    finally:
        live.kill()                        # kill -9, before any checkpoint
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 2
    assert "killed (or its log stopped)" in status.stderr()
    assert "before its first checkpoint" in status.stderr()
    code, job = run_to_end(1, tmp_path, out, "restart", out)
    assert code == 2
    one_error_line(job, "before its first checkpoint", f"parsph run CASE -o {out} "
                   "--overwrite")


def test_continue_hints_are_shell_quoted(tmp_path):
    out = tmp_path / "a run's dir"
    code, job = run_to_end(1, tmp_path, out, "run", DEMO, "-o", out,
                           *sets(QUIET + ["time.max_steps=5"]))
    assert code == 0, job.stderr()
    done = next(l for l in (out / "log.txt").read_text().splitlines()
                if l.startswith("done:"))
    hint = re.search(r"continue with: (.*?)\), ", done)[1]
    assert shlex.split(hint) == ["parsph", "restart", str(out), "--set", "time.max_steps=0"]
    status = Launched(serial_command("status", out), tmp_path, env=serial_env())
    assert status.wait() == 5
    hint = re.search(r"continue with `(.*)`", status.stdout())[1]
    assert shlex.split(hint) == ["parsph", "restart", str(out), "--set", "time.max_steps=0"]


def test_an_obstacle_carving_the_fluid_is_reported_in_the_log(tmp_path):
    """The 3-D dam break with its fluid column widened into the obstacle: the log names how
    many fluid particles the obstacle removed, the difference of the fills with and
    without it."""
    import dataclasses
    from parsph.case_setup import tank_geometry
    overrides = ["particles.dp=0.08", "fluid.column_width=2.5", "time.max_steps=1"]
    case = load_case(RUNS / "dambreak3d.toml", overrides)
    n_with = len(tank_geometry(case)[2])
    n_without = len(tank_geometry(dataclasses.replace(case, obstacles=()))[2])
    assert n_without > n_with
    out = tmp_path / "out"
    code, job = run_to_end(1, tmp_path, out, "run", RUNS / "dambreak3d.toml", "-o", out,
                           *sets(overrides))
    assert code == 0, job.stderr()
    assert (f"note: the obstacles overlap the fluid fill and carve {n_without - n_with} fluid "
            f"particles out of it ({n_with} of {n_without} remain)") in \
        (out / "log.txt").read_text()
    # the column of the case as given does not reach the obstacle: no such line
    out2 = tmp_path / "out2"
    code, job = run_to_end(1, tmp_path, out2, "run", RUNS / "dambreak3d.toml", "-o", out2,
                           *sets(overrides[:1] + overrides[2:]))
    assert code == 0, job.stderr()
    assert "carve" not in (out2 / "log.txt").read_text()
