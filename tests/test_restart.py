"""Checkpoints and restart (docs/design.md property 3): a run interrupted and continued from a
checkpoint, on the same or another rank count, is the run that was never interrupted.

Case: runs/demo.toml (SPHERIC Test 10 at dp = 7.5 mm, 1440 fluid + 1568 wall particles)
with every scheme on, so every persistent field (psi, p_VCS, p_VEM-II) is in play.
"""
import json
import os
import signal
import sys

import h5py
import numba
import numpy as np
import pytest
from faults import Launched, run_watched, serial_env
from mpitools import (ALL_ON, ROOT, RUNS, assert_identical, assert_timeseries_match, mpi_env,
                      parsph_command, run_parsph)

from parsph import case_setup, simulation
from parsph.analysis import open_run
from parsph.config import load_case
from parsph.io.checkpoint import field_checksum, list_checkpoints, read_checkpoint
from parsph.parallel import SerialDomain
from parsph.runlog import read_pieces, recomputed_steps, summary
from parsph.simulation import Run

DEMO = RUNS / "demo.toml"
OUTPUTS = ["output.timeseries_every=0.002", "output.fields_every=0.01",
           "output.progress_every=1e9"]
N_STEPS = 240


def parsph(*args):
    return run_watched([sys.executable, "-m", "parsph.cli", *map(str, args)],
                       env=serial_env(), cpu_is_progress=True)


def assert_no_duplicate_times(out):
    t = open_run(out).time.values
    assert np.all(np.diff(t) > 0), "time series has duplicated or unordered times"


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The reference: N_STEPS steps in one go, one rank."""
    out = tmp_path_factory.mktemp("full") / "out"
    case = load_case(DEMO, ALL_ON + OUTPUTS + [f"time.max_steps={N_STEPS}"])
    Run(case, out, echo=False).run()
    return out


def never_built(*args):
    raise AssertionError("a restart built the initial particles")


def test_exact_restart_one_rank(uninterrupted, tmp_path, monkeypatch):
    out = tmp_path / "out"
    case = load_case(DEMO, ALL_ON + OUTPUTS + [f"time.max_steps={N_STEPS // 2}"])
    Run(case, out, echo=False).run()
    # the restart takes its cell grid from the case (parsph.hull), never from the
    # particles of t = 0: it continues without building them
    monkeypatch.setattr(case_setup, "tank_geometry", never_built)
    monkeypatch.setattr(simulation, "build_particles", never_built)
    Run.restart(out, [f"time.max_steps={N_STEPS}"], echo=False).run()
    monkeypatch.undo()
    assert_identical(uninterrupted, out)
    a, b = open_run(uninterrupted), open_run(out)
    assert a.sizes == b.sizes
    for v in a.data_vars:     # same rank count: the time series are equal bit for bit
        assert np.array_equal(a[v].values, b[v].values, equal_nan=True), v
    assert np.array_equal(a.time.values, b.time.values)
    assert_no_duplicate_times(out)
    assert (uninterrupted / "fields" / "index.json").read_text() == \
        (out / "fields" / "index.json").read_text()
    log = (out / "log.txt").read_text()
    assert f"restart from {out}/checkpoints/ckpt_{N_STEPS // 2:09d}.h5" in log
    assert "other software" not in log and log.count("software: python ") == 2


def test_exact_restart_two_to_three_ranks(uninterrupted, tmp_path):
    out = tmp_path / "out"
    run_parsph(2, DEMO, out, ALL_ON + OUTPUTS + [f"time.max_steps={N_STEPS // 2}"])
    with h5py.File(out / "checkpoints" / f"ckpt_{N_STEPS // 2:09d}.h5") as f:
        assert int(f.attrs["ranks"]) == 2
    run_parsph(3, DEMO, out, [f"time.max_steps={N_STEPS}"], command="restart")
    assert_identical(uninterrupted, out)
    assert_timeseries_match(uninterrupted, out)
    assert_no_duplicate_times(out)


def test_exact_restart_of_the_converged_vem_plus(tmp_path):
    # the warm start of the conjugate gradients (p_VEM-II) and the iteration count are
    # state: 2 ranks for half the steps, then 3 ranks, equal the run in one go
    # (100 steps: each costs tens of CG iterations)
    steps = 100
    cg = ALL_ON + ['scheme.vem_plus_solver="cg"'] + OUTPUTS
    ref = run_parsph(1, DEMO, tmp_path / "ref", cg + [f"time.max_steps={steps}"])
    out = tmp_path / "out"
    run_parsph(2, DEMO, out, cg + [f"time.max_steps={steps // 2}"])
    run_parsph(3, DEMO, out, [f"time.max_steps={steps}"], command="restart")
    assert_identical(ref, out)
    assert_timeseries_match(ref, out)
    assert open_run(out).vem_plus_iterations_total.values[-1] > steps


def test_collective_checkpoint_on_2_and_4_ranks(uninterrupted, tmp_path):
    assert h5py.get_config().mpi, "h5py is not built against parallel HDF5"
    ref = uninterrupted / "checkpoints" / f"ckpt_{N_STEPS:09d}.h5"
    ref_rows, _ = read_checkpoint(ref, SerialDomain(None))
    order = np.argsort(ref_rows["gid"])
    for n in (2, 4):
        out = tmp_path / f"n{n}"
        run_parsph(n, DEMO, out, ALL_ON + OUTPUTS + [f"time.max_steps={N_STEPS}"])
        path = out / "checkpoints" / f"ckpt_{N_STEPS:09d}.h5"
        with h5py.File(path) as f:
            assert int(f.attrs["ranks"]) == n
        rows, _ = read_checkpoint(path, SerialDomain(None))
        o = np.argsort(rows["gid"])
        for name in ref_rows:     # the same particles, whatever rank wrote which row
            assert np.array_equal(rows[name][o], ref_rows[name][order]), name


def test_checksum_is_additive_over_any_split():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(1001, 2))
    whole = field_checksum(a, 0)
    for cut in (1, 500, 1000):
        parts = (field_checksum(a[:cut], 0) + field_checksum(a[cut:], cut)) % 2**64
        assert parts == whole
    b = a.copy()
    b[700, 1] = np.nextafter(b[700, 1], 1.0)      # one bit
    assert field_checksum(b, 0) != whole
    assert field_checksum(a[::-1].copy(), 0) != whole   # row order matters


@pytest.fixture
def three_checkpoints(tmp_path):
    out = tmp_path / "out"
    case = load_case(DEMO, OUTPUTS + ["time.max_steps=150", "checkpoint.every_sim_time=0.005"])
    Run(case, out, echo=False).run()
    found = list_checkpoints(out)
    assert len(found) == 3     # checkpoint.keep = 3
    return out, found


def test_truncated_checkpoint_falls_back_to_previous(three_checkpoints):
    out, found = three_checkpoints
    newest, previous = found[0][1], found[1][1]
    size = os.path.getsize(newest)
    with open(newest, "r+b") as f:
        f.truncate(size // 2)
    res = parsph("restart", out, "--set", "time.max_steps=160")
    assert res.returncode == 0, res.stderr
    assert f"skipping checkpoint {newest}" in res.stdout
    log = (out / "log.txt").read_text()
    assert f"restart from {previous}" in log and f"skipping checkpoint {newest}" in log


def test_corrupted_checkpoint_fails_its_checksum(three_checkpoints):
    out, found = three_checkpoints
    newest = found[0][1]
    with h5py.File(newest) as f:
        offset = f["particles/vel"].id.get_offset()
    with open(newest, "r+b") as f:      # flip bits inside the velocity data
        f.seek(offset + 800)
        byte = f.read(1)
        f.seek(offset + 800)
        f.write(bytes([byte[0] ^ 0x10]))
    with pytest.raises(Exception, match="checksum mismatch in field.*vel"):
        read_checkpoint(newest, SerialDomain(None))
    res = parsph("restart", out, "--set", "time.max_steps=160")
    assert res.returncode == 0 and f"skipping checkpoint {newest}" in res.stdout


def test_half_written_checkpoint_is_ignored(three_checkpoints):
    out, found = three_checkpoints
    tmp = out / "checkpoints" / "ckpt_000000999.h5.tmp"    # what a kill -9 leaves
    tmp.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    res = parsph("restart", out, "--set", "time.max_steps=160")
    assert res.returncode == 0, res.stderr
    assert f"restart from {found[0][1]}" in (out / "log.txt").read_text()
    assert not tmp.exists()       # cleaned up with the old checkpoints


def test_restart_refuses_physics_changes(three_checkpoints):
    out, _ = three_checkpoints
    res = parsph("restart", out, "--set", "physics.alpha=0.02")
    assert res.returncode == 2
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "physics.alpha: cannot change on restart" in err
    res = parsph("restart", out, "--set", "particles.dp=0.005")
    assert res.returncode == 2 and "particles.dp" in res.stderr
    res = parsph("restart", out / "nothing-here")
    assert res.returncode == 2 and "nothing-here: no such run directory" in res.stderr
    (out / "empty").mkdir()
    res = parsph("restart", out / "empty")
    assert res.returncode == 2 and "empty: not a parsph run directory" in res.stderr
    assert list((out / "empty").iterdir()) == []      # not even a lock left behind


def test_a_restart_on_other_software_says_it_may_part(three_checkpoints):
    """Checkpoints and the final state record the software and CPU they were computed with;
    a restart on another numba (or numpy, CPU, ...) logs that its continuation may differ
    from the uninterrupted run's bits (docs/design.md property 3)."""
    out, found = three_checkpoints
    newest = found[0][1]
    with h5py.File(newest, "r+") as f:
        stack = json.loads(f.attrs["software_json"])
        assert stack["numpy"] == np.__version__ and stack["numba"] == numba.__version__
        assert stack["h5py"] == h5py.__version__ and stack["cpu"]
        f.attrs["software_json"] = json.dumps(dict(stack, numba="0.0.1"))
    with h5py.File(out / "final.h5") as f:
        assert json.loads(f.attrs["software_json"]) == stack
    res = parsph("restart", out, "--set", "time.max_steps=160")
    assert res.returncode == 0, res.stderr
    log = (out / "log.txt").read_text()
    assert f"restart from {newest}" in log
    assert (f"warning: this restart computes with other software than the checkpoint was "
            f"written with (numba 0.0.1 -> {numba.__version__})") in log


def launch_and_signal(cmd, env, out, sig, seen=None):
    """Start cmd (a run into `out`), send `sig` once `seen` is in its log (or, without
    `seen`, as soon as the log exists), wait for the end; (exit code, stderr)."""
    job = Launched(cmd, out.parent / f"{out.name}-job", log=out / "log.txt", env=env)
    try:
        if seen:
            job.wait_for_log(seen)
        else:
            job.wait_for_file(out / "log.txt")
        job.send_signal(sig)
        code = job.wait()
    finally:
        job.kill()
    return code, job.stderr()


def test_sigterm_checkpoints_and_exits_zero(tmp_path):
    out = tmp_path / "out"
    code, err = launch_and_signal([sys.executable, "-m", "parsph.cli", "run", str(DEMO), "-o",
                                   str(out), "--set", "output.progress_every=0.5"],
                                  serial_env(), out, signal.SIGTERM, seen="ETA")   # stepping
    assert code == 0, err
    log = (out / "log.txt").read_text()
    assert "stopped on SIGTERM" in log and "parsph restart" in log
    (step, path), = list_checkpoints(out)
    rows, attrs = read_checkpoint(path, SerialDomain(None))
    assert attrs["step"] == step > 0 and len(rows["gid"]) == 3008
    assert not (out / "final.h5").exists()
    status = parsph("status", out)
    assert status.returncode == 1 and "unfinished" in status.stdout
    res = parsph("restart", out, "--set", f"time.max_steps={step + 20}")
    assert res.returncode == 0, res.stderr
    shown = parsph("status", out, "--pieces")
    assert shown.returncode == 5          # stopped at time.max_steps, can be continued
    assert_no_duplicate_times(out)
    # the log tells how the run was split: the two pieces, read back from its real lines
    pieces = read_pieces(out)
    assert [(p.source, p.ranks, p.step_start, p.step_end, p.ended) for p in pieces] == [
        ("start", 1, 0, step, "stopped on SIGTERM"),
        (os.path.basename(path), 1, step, step + 20, "done (time.max_steps)")]
    assert pieces[0].t_end == round(attrs["time"], 6) == pieces[1].t_start < pieces[1].t_end
    assert all(p.wall > 0 and not p.remarks for p in pieces)
    assert summary(pieces) in shown.stdout and recomputed_steps(pieces) == [0, 0]


def test_signal_during_set_up_stops_after_the_first_step(tmp_path):
    # the command line installs its handlers before anything heavy: a SIGUSR1 while the
    # case is being set up is kept and honoured after the first step
    out = tmp_path / "out"
    # the log is written before the particles are built
    code, err = launch_and_signal([sys.executable, "-m", "parsph.cli", "run", str(DEMO), "-o",
                                   str(out)], serial_env(), out, signal.SIGUSR1)
    assert code == 0, err
    (step, _), = list_checkpoints(out)
    assert step == 1 and "stopped on SIGUSR1" in (out / "log.txt").read_text()


def mpirun_and_signal(out, sig):
    return launch_and_signal(parsph_command(2, "run", DEMO, "-o", out, "--set",
                                            "output.progress_every=0.5"), mpi_env(), out, sig,
                             seen="ETA")


def test_sigusr1_to_mpirun_checkpoints_and_exits_zero(tmp_path):
    # Open MPI's mpirun forwards SIGUSR1 to the ranks (what Slurm's --signal=USR1 does for
    # srun tasks): every rank stops after the same step, checkpoints, exits 0.
    out = tmp_path / "out"
    code, err = mpirun_and_signal(out, signal.SIGUSR1)
    assert code == 0, err
    assert "stopped on SIGUSR1" in (out / "log.txt").read_text()
    (_, path), = list_checkpoints(out)
    with h5py.File(path) as f:
        assert int(f.attrs["ranks"]) == 2 and int(f.attrs["complete"]) == 1


def test_sigterm_to_mpirun_leaves_a_valid_checkpoint(tmp_path):
    # SIGTERM to mpirun itself: Open MPI 4.1 sends SIGTERM to the ranks and SIGKILL 1 s
    # later (odls_base_sigkill_timeout); the ranks checkpoint within that second and exit
    # 0, but mpirun reports its own kill with exit code 1 whatever the ranks returned.
    out = tmp_path / "out"
    mpirun_and_signal(out, signal.SIGTERM)
    assert "stopped on SIGTERM" in (out / "log.txt").read_text()
    (_, path), = list_checkpoints(out)
    rows, _ = read_checkpoint(path, SerialDomain(None))
    assert len(rows["gid"]) == 3008


def test_sigterm_to_graceful_mpirun_exits_zero(tmp_path):
    # scripts/mpirun-graceful: SIGTERM to the launcher reaches the ranks as SIGUSR1.
    out = tmp_path / "out"
    cmd = [str(ROOT / "scripts" / "mpirun-graceful")] + parsph_command(2, "run", DEMO, "-o",
                                                                       out)[1:]
    code, err = launch_and_signal(cmd + ["--set", "output.progress_every=0.5"], mpi_env(), out,
                                  signal.SIGTERM, seen="ETA")
    assert code == 0, err
    assert "stopped on SIGUSR1" in (out / "log.txt").read_text()
    (_, path), = list_checkpoints(out)
    rows, attrs = read_checkpoint(path, SerialDomain(None))
    assert attrs["ranks"] == 2 and len(rows["gid"]) == 3008


def test_wall_budget_stops_cleanly(tmp_path):
    out = tmp_path / "out"
    res = parsph("run", DEMO, "-o", out, "--set", "time.wall_budget=2.0")
    assert res.returncode == 0, res.stderr
    assert "stopped on the wall-clock budget" in (out / "log.txt").read_text()
    assert len(list_checkpoints(out)) == 1
    assert parsph("status", out).returncode == 1
