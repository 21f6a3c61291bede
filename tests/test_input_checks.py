"""Input that used to give a traceback, a wrong count or a silent run, each given to the
command line for real and the outcome asserted: a user mistake is one line on stderr
naming the key or the file, exit 2, no traceback, no warning first, and nothing made in
the output directory, so that a correct run there afterwards is not refused; `parsph
info` refuses the same input the same way.

Cases: runs/hydrostatic.toml (2-D, 1,250 fluid particles) and runs/hydrostatic3d.toml (3-D,
with an obstacle); a few steps each.
"""
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from faults import run_watched, serial_command, serial_env

from parsph.analysis import open_run
from parsph.config import load_case
from parsph.schema import CFL_MAX
from parsph.io.checkpoint import checkpoint_header

ROOT = Path(__file__).resolve().parents[1]
HYDRO = ROOT / "runs" / "hydrostatic.toml"
HYDRO3D = ROOT / "runs" / "hydrostatic3d.toml"
SHORT = ["--set", "time.max_steps=3", "--set", "output.progress_every=1e9"]


def parsph(*args):
    return run_watched(serial_command(*args), env=serial_env(), cwd=ROOT,
                       cpu_is_progress=True)


def one_error_line(r, *needles, code=2):
    """The line of a refused command: exit `code`, one line on stderr (no traceback, no
    warning before it) holding every needle."""
    assert r.returncode == code, (r.returncode, r.stdout[-1000:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr + r.stdout, r.stderr
    assert "Warning" not in r.stderr, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def refused(case, out, *args, needles):
    """`parsph info` and `parsph run -o out` both refuse `case` with one line holding the
    needles, and the run makes nothing at `out`."""
    one_error_line(parsph("info", case, *args), *needles)
    line = one_error_line(parsph("run", case, "-o", out, *args), *needles)
    assert not out.exists(), sorted(p.name for p in out.iterdir())
    return line


def correct_run_succeeds(out):
    r = parsph("run", HYDRO, "-o", out, *SHORT)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "final.h5").is_file()


def case_file(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


# ------------------------------------------------------------------------------------------
# item 5: names HDF5 or a file name cannot hold; a case file that is not UTF-8
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("old,new,key", [
    ('name = "bottom"', 'name = "tank/bottom"', "probes[0].name"),    # an HDF5 group
    ('name = "centre"', 'name = "centre/x"', "gauges[0].name"),
    ('name = "mid"', 'name = "mid depth"', "probes[1].name"),         # a command line
    ('name = "bottom"', 'name = "-bottom"', "probes[0].name"),        # an option
], ids=["probe-slash", "gauge-slash", "probe-space", "probe-leading-dash"])
def test_a_name_hdf5_or_a_file_cannot_hold_is_refused_before_any_file(tmp_path, old, new,
                                                                        key):
    text = HYDRO.read_text()
    assert text.count(old) == 1
    case = case_file(tmp_path, text.replace(old, new))
    out = tmp_path / "out"
    line = refused(case, out, *SHORT, needles=(key, new.split('"')[1], "not a valid name"))
    assert "HDF5" in line
    # nothing was left behind (no lock, log or run.toml): the next run there is not refused
    correct_run_succeeds(out)


def test_the_name_rule_admits_the_names_of_the_cases():
    """Every probe and gauge name of runs/*.toml passes the rule (they all load)."""
    names = []
    for path in sorted((ROOT / "runs").glob("*.toml")):
        case = load_case(path)
        names += [p.name for p in case.probes] + [g.name for g in case.gauges]
    assert "sensor1_5ms" in names and len(names) >= 10


@pytest.mark.parametrize("data,bad,offset", [
    (b"\xff", "0xff", 0),
    (HYDRO.read_bytes().replace(b"at rest", b"au repos, \xe9t\xe9"), "0xe9", None),
], ids=["one-byte", "latin-1-description"])
def test_a_case_file_that_is_not_utf8_is_one_line(tmp_path, data, bad, offset):
    offset = data.index(bytes.fromhex(bad[2:])) if offset is None else offset
    case = case_file(tmp_path, data)
    out = tmp_path / "out"
    refused(case, out, *SHORT, needles=(str(case), "not UTF-8",
                                        f"byte {bad} at offset {offset}"))
    correct_run_succeeds(out)


# ------------------------------------------------------------------------------------------
# item 6: limits.max_dt_min_steps counts steps
# ------------------------------------------------------------------------------------------

# time.dt_min_coef = 0.3 above time.cfl = 0.2: every CFL step is raised to dt_min, so every
# step is taken at dt_min, and the run must stop at step N + 1
N_DT_MIN = 40
COLLAPSE = ["--set", "time.dt_min_coef=0.3", "--set", f"limits.max_dt_min_steps={N_DT_MIN}",
            "--set", "output.timeseries_every=0.001", "--set", "output.fields_every=0",
            "--set", "output.progress_every=1e9"]
STOP = N_DT_MIN + 1


@pytest.fixture(scope="module")
def collapsed(tmp_path_factory):
    """The hydrostatic tank run with every step at dt_min, stopped by the count."""
    out = tmp_path_factory.mktemp("collapse") / "out"
    r = parsph("run", HYDRO, "-o", out, *COLLAPSE)
    return out, r


def test_max_dt_min_steps_counts_steps_not_dt_evaluations(collapsed):
    out, r = collapsed
    one_error_line(r, "parsph: run stopped: the time step collapsed",
                   f"in {STOP} steps, more than limits.max_dt_min_steps = {N_DT_MIN}",
                   code=3)
    log = (out / "log.txt").read_text()
    assert re.search(rf"^FAILED at t = [0-9.]+ s, step {STOP}: ", log, re.M), log[-2000:]
    (failed,) = out.glob("failed_*.h5")
    head = checkpoint_header(failed)
    assert failed.name == f"failed_{STOP:09d}.h5"
    assert int(head["step"]) == STOP and int(head["n_dt_min"]) == STOP
    # every row of the time series: one count per step taken, each step at dt_min
    ds = open_run(out)
    steps, counts = ds.step.values, ds.n_dt_min.values
    assert len(steps) >= 10 and steps[-1] <= N_DT_MIN
    np.testing.assert_array_equal(counts, steps)
    # (each row's dt, the next step's, is dt_min = 0.3 h / c0 exactly)
    dt_min = tomllib.loads((out / "run.toml").read_text())["derived"]["dt_min"]
    assert dt_min == pytest.approx(0.3 * 0.04 / (20 * np.sqrt(9.81 * 0.5)), rel=1e-12)
    np.testing.assert_array_equal(ds.dt.values, dt_min)


def test_a_restart_continues_the_dt_min_count(collapsed, tmp_path):
    """Stopped at step 25 and restarted: the checkpoint holds the count, the restart stops
    at the same step with the same state as the run that was not interrupted."""
    out = tmp_path / "out"
    r = parsph("run", HYDRO, "-o", out, *COLLAPSE, "--set", "time.max_steps=25")
    assert r.returncode == 0, r.stderr[-2000:]
    assert int(checkpoint_header(out / "checkpoints" / "ckpt_000000025.h5")["n_dt_min"]) == 25
    r = parsph("restart", out, "--set", "time.max_steps=0")
    one_error_line(r, f"in {STOP} steps", code=3)
    name = f"failed_{STOP:09d}.h5"
    assert int(checkpoint_header(out / name)["n_dt_min"]) == STOP
    r = parsph("diff", collapsed[0] / name, out / name)
    assert r.returncode == 0 and "bit-identical" in r.stdout, r.stdout[-3000:]


# ------------------------------------------------------------------------------------------
# item 8: keys that were accepted silently
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("setting,key", [("tank.breadth=0.3", "tank.breadth"),
                                         ("tank.y_front=0.1", "tank.y_front")])
def test_a_2d_tank_refuses_a_breadth(tmp_path, setting, key):
    line = refused(HYDRO, tmp_path / "out", *SHORT, "--set", setting,
                   needles=(key, "'rectangular' is 2-D"))
    assert line.startswith(f"parsph: error: {key} = ")


def test_a_resolved_2d_case_lists_the_breadth_and_still_loads(collapsed):
    """OUT/run.toml lists every key, tank.breadth and tank.y_front at their defaults: it
    loads (and so does the checkpoint's case: test_a_restart_continues_the_dt_min_count)."""
    run_toml = collapsed[0] / "run.toml"
    text = run_toml.read_text()
    assert "\nbreadth = 0.062\n" in text and "\ny_front = -0.031\n" in text
    r = parsph("info", run_toml)
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_hdp_below_the_kernel_range_is_refused(tmp_path):
    # hdp = 0.5: 2h = dp holds no neighbour, the kernel sum of the lattice is W(0) dp^2 =
    # 7 / (4 pi 0.25) = 2.228, so rhoref would be 2228 kg/m^3 (what the issue saw)
    assert 7 / (4 * np.pi * 0.25) == pytest.approx(2.228, abs=5e-4)
    refused(HYDRO, tmp_path / "out", *SHORT, "--set", "particles.hdp=0.5",
            needles=("particles.hdp = 0.5", "below 1", "here 2.228", "0 neighbours",
                     "rhoref would be about 2228 kg/m^3", "1.038 at hdp = 1"))
    refused(HYDRO, tmp_path / "out", *SHORT, "--set", "particles.hdp=0.9",
            needles=("particles.hdp = 0.9", "here 1.058"))
    r = parsph("info", HYDRO, "--set", "particles.hdp=1.0")     # the bound itself
    assert r.returncode == 0 and "h = 0.02" in r.stdout, r.stderr


OBSTACLE = """
[[obstacles]]
name = "block"
lo = [0.02, 0.02, 0.0]
hi = [0.1, 0.1, 0.1]
"""


@pytest.mark.parametrize("z,inside", [(0.05, True), (0.089, True), (0.1, False),
                                      (0.095, False), (0.15, False)],
                         ids=["centre", "dp/2+", "top-face", "within-dp/2", "above"])
def test_a_probe_inside_an_obstacle_is_refused(tmp_path, z, inside):
    """The block stands on the floor of the 3-D hydrostatic box (dp = 0.02 m); the probe
    `mid` is moved over its middle, x = y = 0.06 m, at height z: more than dp/2 = 0.01 m
    below the top face (and 0.04 m from the sides) it is in the solid."""
    text = HYDRO3D.read_text()
    old = 'name = "mid"\nx = 0.15\ny = 0.1\nz = 0.1\n'
    assert old in text
    text = text.replace(old, f'name = "mid"\nx = 0.06\ny = 0.06\nz = {z}\n') + OBSTACLE
    case = case_file(tmp_path, text)
    if inside:
        depth = min(0.1 - z, 0.04)
        refused(case, tmp_path / "out", *SHORT,
                needles=("probes[1] (mid)", "inside obstacles[0] (block)",
                         f"{depth:.3g} m from its nearest liquid face", "reads 0 Pa"))
    else:
        r = parsph("info", case)
        assert r.returncode == 0 and r.stderr == "", r.stderr


def test_cfl_above_the_stability_bound_is_refused(tmp_path):
    above = round(CFL_MAX + 0.05, 6)
    refused(HYDRO, tmp_path / "out", *SHORT, "--set", f"time.cfl={above}",
            needles=(f"time.cfl = {above:g}", f"above {CFL_MAX:g}", "docs/theory.md §10.1"))
    r = parsph("info", HYDRO, "--set", f"time.cfl={CFL_MAX}")     # the bound itself
    assert r.returncode == 0 and r.stderr == "", r.stderr


# ------------------------------------------------------------------------------------------
# item 9c: an empty motion table
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("text", ["", "# time [s]  angle [deg]\n\n# no rows yet\n"],
                         ids=["empty", "comments-only"])
def test_an_empty_motion_table_is_one_line_without_a_warning(tmp_path, text):
    table = case_file(tmp_path, text, name="roll.dat")
    line = refused(HYDRO, tmp_path / "out", *SHORT, "--set",
                   f'motion.roll_table.file="{table}"',
                   needles=("motion.roll_table.file", str(table),
                            "needs at least 2 data rows, got 0"))
    assert line.startswith("parsph: error: ")
