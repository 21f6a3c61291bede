"""The Slurm job scripts (slurm/*.sbatch) against a real Slurm: the single-node one that
`bash scripts/slurm-up` starts (.ci/run does so before `make test`).

Nothing here is skipped silently: without `sinfo`, or with the node not idle, every test
FAILS and says how to start Slurm. Set PARSPH_NO_SLURM=1 to skip them on purpose.

The chain test runs slurm/chain.sbatch with a 1-minute time limit and the warning signal
SIGUSR1 15 s before it. slurmctld checks time limits only every 30 s (on a fixed clock) and
sends the warning at the first check with at most 15 + 30 s left: the first job gets SIGUSR1
15-45 s after it starts, and every later job, which starts a second or two after the check
that stopped its predecessor, at the next check, ~28 s after its start (measured). Each job
spends ~3.5 s (more under load) starting up, so at most ~41 + ~25 s of stepping fit into two
jobs. The test first measures the step rate of runs/demo.toml on 2 ranks (1500 steps) and
gives the chain STEPPING_S = 90 s of steps at that rate (time.max_steps), so it needs at
least 3 jobs at that rate, and more on a machine that slows down (MAX_RESUBMITS allows for
a tenfold slowdown and more). A machine that speeds up after the measurement (a load that
ended) can finish the chain within two jobs: that chain is checked as every chain is, and
the test runs a new one sized by the fastest rate its jobs reached (RATE_MARGIN,
MAX_ATTEMPTS). The last chain's result must be the uninterrupted run's, bit for bit. Idle
machine: ~3.5 min; the test waits as long as the chain advances (NO_PROGRESS_S).
"""
import hashlib
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from faults import run_watched

ROOT = Path(__file__).resolve().parent.parent
VENV_BIN = Path(sys.executable).parent
DEMO = ROOT / "runs" / "demo.toml"
# the chain's case: runs/demo.toml for STEPPING_S seconds of steps (measured rate),
# checkpoints every 0.1 s of simulated time
CHAIN_SETS = ["time.t_end=100.0", "checkpoint.every_sim_time=0.1", "output.progress_every=5"]
STEPPING_S = 90
# a chain that ends within two jobs (the machine sped up after the calibration) is run
# again, sized by RATE_MARGIN times the fastest rate its jobs reached, up to MAX_ATTEMPTS
RATE_MARGIN = 1.5
MAX_ATTEMPTS = 3
# a machine that slows down needs more jobs: ~3 at the calibrated rate, ~30 at a tenth of it
MAX_RESUBMITS = 200
TIME_LIMIT_MIN = 1            # --time=1: the smallest Slurm time limit
WARN_S = 15                   # --signal=USR1@15
# the chain, polled: ~2 min on an idle machine, longer on a busy one. It fails only when it
# stops advancing (no new job, checkpoint or time-series row for NO_PROGRESS_S), or past a
# cap that only a chain resubmitting itself forever reaches; a slow machine is no failure.
NO_PROGRESS_S = 300
CHAIN_CAP_S = 3 * 3600

pytestmark = [pytest.mark.skipif(os.environ.get("PARSPH_NO_SLURM") == "1",
                                 reason="PARSPH_NO_SLURM=1: Slurm tests skipped on request"),
              pytest.mark.alone]


def job_env(**extra):
    """This venv first on PATH, Open MPI's root/oversubscribe settings, one numba thread;
    no SBATCH_*/SLURM_* settings leaking in from the caller."""
    env = {k: v for k, v in os.environ.items()
           if not (k.startswith("SBATCH_") or k.startswith("SLURM_")) or k == "SLURM_CONF"}
    env.update(PATH=f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}",
               OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", NUMBA_NUM_THREADS="1")
    env.update(extra)
    return env


def run(cmd, timeout, **kw):
    """cmd under `timeout` (Slurm commands can block forever) and a subprocess timeout."""
    return subprocess.run(["timeout", str(timeout), *map(str, cmd)], capture_output=True,
                          text=True, timeout=timeout + 15, cwd=ROOT, **kw)


def parsph(*args):
    return run_watched([sys.executable, "-m", "parsph.cli", *args], env=job_env(), cwd=ROOT,
                       cpu_is_progress=True)


@pytest.fixture(scope="module")
def slurm():
    how = ("start it with `bash scripts/slurm-up` (as root; .ci/run does), "
           "or set PARSPH_NO_SLURM=1 to skip the Slurm tests")
    if shutil.which("sinfo") is None or shutil.which("sbatch") is None:
        pytest.fail(f"Slurm client commands (sinfo, sbatch) not found: {how}", pytrace=False)
    state, until = "", time.monotonic() + 30
    while time.monotonic() < until:     # a previous job may still be completing
        res = run(["sinfo", "-h", "-n", "localhost", "-o", "%T"], 10)
        state = res.stdout.strip() or res.stderr.strip() or f"exit {res.returncode}"
        if res.returncode == 0 and state == "idle":
            return
        time.sleep(1)
    pytest.fail(f"the Slurm node 'localhost' is not idle (sinfo says: {state!r}): {how}",
                pytrace=False)


def test_srun_two_tasks_are_one_mpi_world(slurm):
    """A plain `srun -n 2` must give one 2-rank world (MpiDefault=pmix), not singletons."""
    code = ("from mpi4py import MPI; c = MPI.COMM_WORLD; "
            "print('rank', c.rank, 'size', c.size, flush=True)")
    res = run(["srun", "-n", "2", "--time=2", "--job-name=parsph-test-srun",
               sys.executable, "-m", "mpi4py", "-c", code], 120, env=job_env())
    assert res.returncode == 0, res.stdout + res.stderr
    lines = sorted(l for l in res.stdout.splitlines() if l.startswith("rank "))
    assert lines == ["rank 0 size 2", "rank 1 size 2"], res.stdout + res.stderr


def read_time(out):
    with h5py.File(out / "timeseries.h5", "r") as f:
        return f["time"][:]


def mpi_parsph(*args):
    """A 2-rank parsph command, waited on for as long as its output (and, for `run ... -o
    OUT`, its log and time series) advance."""
    out = Path(args[list(args).index("-o") + 1]) if "-o" in args else None
    return run_watched(["mpiexec", "-n", "2", sys.executable, "-m", "mpi4py", "-m",
                        "parsph.cli", *args], env=job_env(), cwd=ROOT,
                       log=out / "log.txt" if out else None,
                       watch=[out / "timeseries.h5"] if out else ())


def steps_per_second(tmp_path):
    """The 2-rank step rate of runs/demo.toml on this machine now, launched as the chain's
    jobs are (srun: mpiexec binds its ranks to cores, srun here does not, and on a busy
    machine the two rates were measured 2-10 times apart); also warms numba's cache, so
    no chain job spends its first seconds compiling."""
    out = tmp_path / "calibrate"
    res = run_watched(["srun", "-n", "2", "--job-name=parsph-test-calibrate", sys.executable,
                       "-m", "mpi4py", "-m", "parsph.cli", "run", DEMO, "-o", out, "--set",
                       "time.max_steps=1500"], env=job_env(), cwd=ROOT, log=out / "log.txt")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    done = next(l for l in _text(out / "log.txt").splitlines() if l.startswith("done:"))
    return float(re.search(r"\(([0-9.]+) steps/s", done).group(1))


def test_chain_resubmits_itself_and_equals_the_uninterrupted_run(slurm, tmp_path):
    rate = steps_per_second(tmp_path)
    sources = source_digest()
    attempts = []
    for attempt in range(1, MAX_ATTEMPTS + 1):
        sets = CHAIN_SETS + [f"time.max_steps={int(rate * STEPPING_S)}"]
        chain = run_chain(tmp_path / f"chain-{attempt}", sets)
        attempts.append(f"{rate:.0f} steps/s: {len(chain.lines)} jobs at {chain.job_rates} steps/s")
        if len(chain.lines) >= 3:
            break
        # the chain ended, correctly, within two jobs: its jobs stepped faster than the
        # calibration (the machine was busier while it was measured), so its length was too
        # short to need resubmissions; try again, sized by the fastest rate seen since
        rate = max([rate, *chain.job_rates]) * RATE_MARGIN
    assert len(chain.lines) >= 3 and chain.counts[-1] >= 2, (
        f"fewer than 2 resubmissions in {MAX_ATTEMPTS} chains, each sized by the fastest "
        f"step rate seen before it ({'; '.join(attempts)})\n{chain.why}")

    # the reference: the same case in one go, outside Slurm
    ref = tmp_path / "ref"
    t_ref = time.monotonic()
    res = mpi_parsph("run", DEMO, "-o", ref, *[x for s in sets for x in ("--set", s)])
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    with h5py.File(ref / "final.h5") as f:
        assert int(f.attrs["ranks"]) == 2
    t_ref = time.monotonic() - t_ref

    diff = parsph("diff", ref / "final.h5", chain.out / "final.h5")
    if diff.returncode != 0 and source_digest() != sources:
        pytest.fail("parsph/ was edited while this test ran, so the reference and the chain "
                    "ran different code: run it again", pytrace=False)
    assert diff.returncode == 0, f"{diff.stdout}{diff.stderr}\n{chain.why}"
    t_chain_series, t_ref_series = read_time(chain.out), read_time(ref)
    assert np.all(np.diff(t_chain_series) > 0), "duplicated or unordered times in the series"
    assert len(t_chain_series) == len(t_ref_series)
    assert np.array_equal(t_chain_series, t_ref_series)

    # for the record (pytest -rP shows it): when each job got its signal
    secs = re.findall(r"srun exit 0 after (\d+) s", chain.log)
    print(f"chains: {'; '.join(attempts)}; reference {t_ref:.0f} s; last chain "
          f"{chain.seconds:.0f} s; jobs ran {secs} s; stopped on SIGUSR1 at t = {chain.stops}")


class Chain:
    """A finished chain of slurm/chain.sbatch: its output directory, chain.log lines and
    resubmission counts, the Slurm outputs of its jobs, their step rates and signal times."""

    def __init__(self, out, seconds, job_outputs):
        self.out, self.seconds = out, seconds
        self.log = _text(out / "chain.log")
        self.lines = self.log.splitlines()
        self.counts = [int(m.group(1)) for m in
                       (re.search(r" resubmission (\d+)/", l) for l in self.lines) if m]
        text = "".join(job_outputs.values())
        self.stops = re.findall(r"stopped on SIGUSR1 at t = ([0-9.]+) s", text)
        # each job's summary line ("stopped on SIGUSR1 ..." or "done: ...") gives its rate
        self.job_rates = [float(r) for r in re.findall(
            r"^(?:stopped on SIGUSR1|done:) .*?\(([0-9.]+) steps/s", text, re.M)]
        self.why = "chain.log:\n" + self.log + "\njob outputs (tails):\n" + "\n".join(
            f"--- {k}\n{v[-1500:]}" for k, v in job_outputs.items())


def run_chain(out, sets):
    """Submit slurm/chain.sbatch for runs/demo.toml with `sets` into `out`, wait for as long
    as it advances, and check that it ran as a chain must: one chain.log line per job, in
    order, every job but the last unfinished and resubmitted after the warning signal, the
    last one done. Returns the Chain."""
    out.mkdir(parents=True)
    name = f"parsph-test-chain-{os.getpid()}-{out.name}"
    env = job_env(CASE=str(DEMO), OUT=str(out / "run"), SETS=" ".join(sets),
                  MAX_RESUBMITS=str(MAX_RESUBMITS), ENV_SCRIPT=str(ROOT / "scripts" / "env.sh"),
                  SBATCH_TIMELIMIT=str(TIME_LIMIT_MIN), SBATCH_SIGNAL=f"USR1@{WARN_S}",
                  SBATCH_JOB_NAME=name, SBATCH_OUTPUT=str(out / "slurm-%j.out"))
    t_chain = time.monotonic()
    try:
        res = run(["sbatch", "--parsable", "--ntasks=2", ROOT / "slurm" / "chain.sbatch"], 60,
                  env=env)
        assert res.returncode == 0, res.stdout + res.stderr
        first = res.stdout.strip().split(";")[0]
        # the chain is over when no job of that name is queued or running: each job
        # submits its successor before it ends
        last_progress, last_seen = None, time.monotonic()
        while True:
            q = run(["squeue", "-h", "-n", name, "-o", "%i %T"], 30)
            if q.returncode == 0 and not q.stdout.strip():
                break
            now = time.monotonic()
            progress = chain_progress(out / "run", q.stdout)
            if progress != last_progress:
                last_progress, last_seen = progress, now
            why = f"queue: {q.stdout}{q.stderr}; chain.log:\n{_text(out / 'run' / 'chain.log')}"
            assert now - last_seen < NO_PROGRESS_S, (
                f"chain (first job {first}) made no progress for {NO_PROGRESS_S} s (jobs, "
                f"checkpoints, rows: {progress}); {why}")
            assert now - t_chain < CHAIN_CAP_S, (
                f"chain (first job {first}) still going after {CHAIN_CAP_S} s; {why}")
            time.sleep(2)
    finally:
        run(["scancel", "-n", name], 30)
    chain = Chain(out / "run", time.monotonic() - t_chain,
                  {p.name: p.read_text() for p in sorted(out.glob("slurm-*.out"))})

    why = chain.why
    status = parsph("status", chain.out)
    # 5: stopped at the time.max_steps the chain was given as its end, before t_end
    assert status.returncode == 5, f"parsph status: {status.stdout}{status.stderr}\n{why}"
    assert chain.lines and chain.counts == list(range(len(chain.lines))), why   # one per job
    assert "chain done" in chain.lines[-1] and "CHAIN STOPPED" not in chain.log, why
    assert all("unfinished" in l and "resubmitted as job" in l for l in chain.lines[:-1]), why
    # every job but the last stopped on the real warning signal, not on a time limit
    assert len(chain.stops) == len(chain.lines) - 1, why
    assert len(chain.job_rates) == len(chain.lines), why
    return chain


def chain_progress(out, queue):
    """What advances while a chain works: the jobs in the queue and logged, the newest
    checkpoint, the rows of the time series."""
    ckpts = sorted(p.name for p in (out / "checkpoints").glob("ckpt_*.h5"))
    try:
        rows = len(read_time(out))
    except (OSError, KeyError, RuntimeError):    # being appended to right now
        rows = -1
    return (queue.split()[:1], len(_text(out / "chain.log").splitlines()),
            ckpts[-1] if ckpts else None, rows)


def source_digest():
    h = hashlib.sha256()
    for p in sorted((ROOT / "parsph").rglob("*.py")):
        h.update(p.read_bytes())
    return h.hexdigest()


def _text(path):
    try:
        return path.read_text()
    except OSError as e:
        return f"({e})"
