"""A case too large for the machine: `parsph info` counts it without
building it and prints the memory estimate; `parsph run` refuses it in one line before
any file is written; a case that fits runs, and the estimate (parsph.memory_model) is
within a stated band of the peak a run measures."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
from faults import run_watched, serial_env

from parsph import memory_model
from parsph.config import load_case
from parsph.schema import CaseError
from parsph.counting import count_particles
from parsph.memory_model import Available, estimate, shortfall

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs"
GIB = 2 ** 30

# runs a command under an address-space limit (RLIMIT_AS, as `ulimit -v`; 0: none) and
# writes its peak resident set (ru_maxrss of the waited child: its VmHWM) to a file
LIMITED = ("import os, resource, subprocess, sys\n"
           "cap, out, cmd = int(sys.argv[1]), sys.argv[2], sys.argv[3:]\n"
           "def limit():\n"
           "    if cap:\n"
           "        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))\n"
           "p = subprocess.Popen(cmd, preexec_fn=limit)\n"
           "_, status, usage = os.wait4(p.pid, 0)\n"
           "open(out, 'w').write(str(usage.ru_maxrss * 1024))\n"
           "sys.exit(os.waitstatus_to_exitcode(status))\n")


def parsph(tmp_path, *args, cap=0):
    """(CompletedProcess, peak resident bytes) of `parsph ARGS` under the limit `cap`."""
    peak = tmp_path / f"peak-{len(list(tmp_path.glob('peak-*')))}"
    cmd = [sys.executable, "-c", LIMITED, str(cap), str(peak), sys.executable, "-m",
           "parsph.cli", *map(str, args)]
    r = run_watched(cmd, env=serial_env(), cwd=ROOT, cpu_is_progress=True)
    return r, int(peak.read_text())


def one_line_error(r):
    assert r.returncode == 2, (r.returncode, r.stdout[-500:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("parsph: error: ")
    return lines[0]


# SPHERIC Test 2 at dp = 0.5 mm: 5,403,200,000 fluid + 181,862,160 wall particles
# (tests/test_counting.py), about 6.6 TB on one rank: no machine of these tests holds it
HUGE = ["runs/dambreak3d.toml", "--set", "particles.dp=0.0005"]
HUGE_COUNTS = "5.59e9 particles (5.40e9 fluid, 1.82e8 wall)"


def test_info_counts_a_case_too_large_without_building_it(tmp_path):
    # under a 2 GiB address space: building the case (1.25 TB at set-up) would fail
    # with a MemoryError at its first large array, so exit 0 means nothing was built
    r, peak = parsph(tmp_path, "info", *HUGE, cap=2 * GIB)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stderr == ""
    out = r.stdout
    assert "# particles: 5403200000 fluid + 181862160 wall = 5585062160" in out
    # the cell grid comes from the case (parsph.hull), not from its particles
    assert "# cell grid: 2112 x 702 x 702 cells of 0.001575 m from (-0.052825, -0.052825, " \
        "-0.052825)" in out
    # set-up 175 MiB + 223 B x 5.585e9 = 1.246e12 B; stepping 217 MiB + (687 + 4 x 122) B
    # x 5.585e9 = 6.563e12 B (memory_model: 122 lattice neighbours within 3.15 dp)
    memory = next(x for x in out.splitlines() if x.startswith("# memory per rank on 1 rank"))
    assert "set-up 1.25 TB" in memory and "stepping 6.56 TB" in memory
    verdict = next(x for x in out.splitlines() if x.startswith("# memory available"))
    assert "does not fit" in verdict and HUGE_COUNTS in verdict
    assert peak < GIB       # the interpreter and the imports


def test_info_estimate_for_ranks_on_this_machine(tmp_path):
    # --ranks 4: the estimate on 4 ranks, each with a quarter of MemAvailable
    r, _ = parsph(tmp_path, "info", *HUGE, "--ranks", "4")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "# cell grid: 2112 x 702 x 702 cells" in r.stdout
    # the layout of 5.6e9 particles from lattice arithmetic (parsph.census), nothing built
    assert "# decomposition (rcb) on 4 rank(s)" in r.stdout
    verdict = next(x for x in r.stdout.splitlines() if x.startswith("# memory available"))
    assert "MemAvailable / 4 ranks, assuming all 4 ranks on this machine" in verdict
    assert "on 4 ranks" in verdict and "does not fit" in verdict


def test_info_reports_the_fluid_an_obstacle_carves(tmp_path):
    # SPHERIC Test 2 with its obstacle moved into the water column, faces on the fluid
    # lattice's cell faces: 10 x 8 x 6 = 480 fluid cells (tests/test_counting.py)
    text = (RUNS / "dambreak3d.toml").read_text().split("[[obstacles]]")[0]
    case = tmp_path / "carved.toml"
    case.write_text(text + '[[obstacles]]\nname = "in_column"\n'
                           'lo = [0.2, 0.2, 0.0]\nhi = [0.6, 0.52, 0.24]\n')
    r, _ = parsph(tmp_path, "info", case)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "# particles: 10370 fluid + " in r.stdout            # 10,850 - 480
    assert "# obstacles carve 480 fluid lattice points out of the fill" in r.stdout
    r, _ = parsph(tmp_path, "info", RUNS / "dambreak3d.toml")
    assert r.returncode == 0 and "carve" not in r.stdout       # its box is beyond the water


def test_run_of_a_case_too_large_is_refused_before_any_file(tmp_path):
    # capped as well, so that a run that failed to refuse ends in a MemoryError here
    # instead of an OOM kill of the machine
    out = tmp_path / "out"
    r, _ = parsph(tmp_path, "run", *HUGE, "-o", out, cap=2 * GIB)
    line = one_line_error(r)
    assert f"particles.dp = 0.0005 m: {HUGE_COUNTS} need about 6.56 TB per rank" in line
    assert "available per rank (MemAvailable / 1 rank)" in line
    assert not out.exists() or not any(out.iterdir())


def test_run_under_an_address_space_limit_is_refused(tmp_path):
    # `ulimit -v` 1 GiB: the 3-D dam break at dp = 12 mm (717,324 particles) needs
    # about 1.0 GB resident, 1.3 GB of address space (measured 1,246 MiB VmPeak,
    # docs/performance.md): refused naming RLIMIT_AS, where it used to die with a
    # MemoryError traceback
    out = tmp_path / "out"
    case = ["runs/dambreak3d.toml", "--set", "particles.dp=0.012"]
    r, _ = parsph(tmp_path, "run", *case, "-o", out, cap=GIB)
    line = one_line_error(r)
    assert "717,324 particles (389,436 fluid, 327,888 wall) need about" in line
    assert "of address space per rank" in line and "(RLIMIT_AS, ulimit -v)" in line
    assert not out.exists() or not any(out.iterdir())
    r, _ = parsph(tmp_path, "info", *case, cap=GIB)
    assert r.returncode == 0 and "(RLIMIT_AS): does not fit" in r.stdout


def test_a_case_that_fits_runs_and_the_estimate_brackets_its_peak(tmp_path):
    # a first short run loads (or compiles) the kernels into numba's cache: the model's
    # baseline is that of kernels loaded from the cache (a compiling run holds 125-135
    # MiB more, docs/performance.md)
    r, _ = parsph(tmp_path, "run", "runs/demo.toml", "-o", tmp_path / "warm",
                  "--set", "time.max_steps=1")
    assert r.returncode == 0, r.stderr[-2000:]
    # SPHERIC Test 10 at dp = 1 mm, 95,028 particles, 3 steps: the model says 288 MiB
    # (BASE_STEP + 787 B x 95,028), a run measured 286 MiB (benchmarks/setup_memory.py:
    # 264 MiB, without the run's outputs). Band: the model was 1.01-1.20 of the peaks it
    # was fitted to and errs high (the neighbour list counted as the full lattice's);
    # 0.85 leaves room for the baseline's spread (intercepts 175-196 MiB of ~290), 1.3 for
    # the conservative terms
    args = ["runs/spheric10.toml", "--set", "particles.dp=0.001", "--set",
            "time.max_steps=3", "--set", "output.fields_every=0.0"]
    r, peak = parsph(tmp_path, "run", *args, "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr[-2000:]
    case = load_case(RUNS / "spheric10.toml", ["particles.dp=0.001"])
    counts = count_particles(case)
    assert counts.total == 95028
    ratio = estimate(case, counts, 1).peak / peak
    print(f"\nestimate / measured peak: {ratio:.3f} (measured {peak / 2 ** 20:.0f} MiB)")
    assert 0.85 <= ratio <= 1.3


# ------------------------------------------------------------------------------------
# the pieces: the verdict, the available memory, the switch
# ------------------------------------------------------------------------------------

def test_set_up_on_many_ranks_costs_the_share_not_the_case():
    # each rank builds 1/P of the gids (parsph.lattice): on 64 ranks the set-up is 223 B
    # per particle of N / 64 in 3-D, below the stepping share, and both fall with P
    case = load_case(RUNS / "dambreak3d.toml", ["particles.dp=0.004"])
    counts = count_particles(case)
    est = estimate(case, counts, 64)
    assert est.setup == memory_model.BASE_SETUP + 223 * -(-counts.total // 64)
    assert est.setup < est.stepping
    wide = estimate(case, counts, 256)
    assert wide.setup < est.setup and wide.stepping < est.stepping
    tight = Available(resident=est.stepping - 1, source="MemAvailable / 64 ranks",
                      address=None)
    line = shortfall(case, counts, est, tight)
    assert "per rank while stepping on 64 ranks" in line and "more ranks on more nodes" in line
    assert "\n" not in line
    roomy = Available(resident=est.peak, source="MemAvailable / 64 ranks", address=None)
    assert shortfall(case, counts, est, roomy) is None


def test_available_is_the_tightest_limit_shared_by_the_node():
    gb = 10 ** 9
    # MemAvailable 16 GB on 4 ranks, no cgroup limit: 4 GB each plus what the rank holds
    a = memory_model.available(4, meminfo=16 * gb, cgroup=False, own=gb // 10,
                               address_limit=0)
    assert a.resident == 4 * gb + gb // 10 and a.source == "MemAvailable / 4 ranks"
    assert a.address is None
    # a cgroup that leaves 6 GB: 1.5 GB each
    a = memory_model.available(4, meminfo=16 * gb, cgroup=(6 * gb, "cgroup memory.max"),
                               own=0, address_limit=3 * gb)
    assert a.resident == 6 * gb // 4 and a.source == "cgroup memory.max / 4 ranks"
    assert a.address == 3 * gb      # per process: not shared


def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_cgroup_limits_v2_and_v1(tmp_path):
    # v2: the job's cgroup has no limit, its parent 8 GiB of which 5 GiB used
    root = tmp_path / "cg2"
    write(tmp_path / "self2", "0::/slurm/job1\n")
    write(root / "slurm" / "job1" / "memory.max", "max\n")
    write(root / "slurm" / "job1" / "memory.current", "1000\n")
    write(root / "slurm" / "memory.max", f"{8 * GIB}\n")
    write(root / "slurm" / "memory.current", f"{5 * GIB}\n")
    assert memory_model.cgroup_left(tmp_path / "self2", root) == (3 * GIB,
                                                                  "cgroup memory.max")
    # v1: "no limit" is written as about 2^63; a limit of 2 GiB with 0.5 GiB used
    root = tmp_path / "cg1"
    write(tmp_path / "self1", "4:memory:/docker/c1\n3:cpu:/docker/c1\n")
    write(root / "memory" / "docker" / "c1" / "memory.limit_in_bytes", f"{2 * GIB}\n")
    write(root / "memory" / "docker" / "c1" / "memory.usage_in_bytes", f"{GIB // 2}\n")
    write(root / "memory" / "memory.limit_in_bytes", "9223372036854771712\n")
    assert memory_model.cgroup_left(tmp_path / "self1", root) == (
        3 * GIB // 2, "cgroup memory.limit_in_bytes")
    # no memory controller at all
    write(tmp_path / "self0", "3:cpu:/\n")
    assert memory_model.cgroup_left(tmp_path / "self0", root) is None


def test_limits_check_memory_false_skips_the_check(monkeypatch):
    from parsph.parallel import SerialDomain
    from parsph.simulation import check_memory
    monkeypatch.setattr(memory_model, "available",
                        lambda k: Available(resident=10 ** 6, source="test", address=None))
    case = load_case(RUNS / "demo.toml")
    with pytest.raises(CaseError, match=r"particles\.dp = 0\.0075 m: 3,008 particles"):
        check_memory(case, SerialDomain(None))
    check_memory(load_case(RUNS / "demo.toml", ["limits.check_memory=false"]),
                 SerialDomain(None))
