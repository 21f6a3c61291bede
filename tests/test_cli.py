"""The command line: `parsph info`, error handling of bad input, `parsph run` outputs,
`parsph diff`, and bit-for-bit determinism of runs."""
from __future__ import annotations

import math
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
from faults import run_watched

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs"
_EXE = Path(sys.executable).with_name("parsph")
PARSPH = [str(_EXE)] if _EXE.exists() else [sys.executable, "-m", "parsph.cli"]


def parsph(*args, cwd=None):
    return run_watched([*PARSPH, *map(str, args)], cwd=cwd or ROOT, cpu_is_progress=True)


# ------------------------------------------------------------------------------------
# parsph info
# ------------------------------------------------------------------------------------

def test_info_spheric10():
    r = parsph("info", RUNS / "spheric10.toml")
    assert r.returncode == 0, r.stderr
    # the output is the resolved case as TOML (plus '#' comment lines): parse it
    doc = tomllib.loads(r.stdout)
    d = doc["derived"]
    # h = hdp dp = 2 x 0.004 m (floating point: 1e-15 relative)
    assert d["h"] == pytest.approx(0.008, rel=1e-15)
    # c0 = coef_sound sqrt(|g| H_fill) = 20 sqrt(9.81 x 0.093) = 19.1032 m/s
    c0 = 20.0 * math.sqrt(9.81 * 0.093)
    assert c0 == pytest.approx(19.1032, abs=1e-4)
    assert d["c0"] == pytest.approx(c0, rel=1e-14)
    # B = c0^2 rho0 / 7, mass rho0 dp^2
    assert d["B"] == pytest.approx(c0 * c0 * 1000.0 / 7.0, rel=1e-14)
    assert d["mass"] == pytest.approx(1000.0 * 0.004 ** 2, rel=1e-14)
    # particle counts: 225 x 23 fluid (0.9/0.004 columns, floor(0.093/0.004) rows);
    # walls: 4 layers of 225 (bottom) + 225 (lid) + 2 x 127 (sides) + 4 corners of 4 x 4
    assert 225 * 23 == 5175 and 4 * (225 + 225 + 2 * 127) + 4 * 16 == 2880
    assert "# particles: 5175 fluid + 2880 wall = 8055" in r.stdout
    assert "h = 0.008" in r.stdout
    assert r.stderr == ""


def test_info_ranks_shares_every_particle_once():
    """`parsph info CASE --ranks 5`: five boxes whose owned particles add up to the case's
    8,055; the two end boxes of SPHERIC Test 10's shallow layer (cut across x) have one
    neighbour rank, the inner ones two, and each halo holds the neighbours' particles in the
    adjacent cell columns (4 particle columns of the 31-row layer and walls: > 0)."""
    r = parsph("info", RUNS / "spheric10.toml", "--ranks", "5")
    assert r.returncode == 0, r.stderr
    rows = [x for x in r.stdout.splitlines() if x.startswith("#   rank ")]
    assert len(rows) == 5
    owned = [int(x.split("owned ")[1].split(",")[0]) for x in rows]
    halo = [int(x.split("halo ")[1].split(",")[0]) for x in rows]
    peers = [int(x.split(", ")[-1].split()[0]) for x in rows]
    assert sum(owned) == 8055 and min(halo) > 0
    assert peers == [1, 2, 2, 2, 1]
    assert "work imbalance" in r.stdout
    r = parsph("info", RUNS / "spheric10.toml", "--ranks", "0")
    _check_one_line_error(r, "--ranks 0")


# ------------------------------------------------------------------------------------
# bad input: exit 2, one line on stderr naming the key, no traceback
# ------------------------------------------------------------------------------------

BAD = [
    ("unknown-key", ["--set", "tank.lenght=0.9"], "tank.lenght"),
    ("wrong-type-string", ["--set", 'particles.dp="abc"'], "particles.dp"),
    ("wrong-type-bare", ["--set", "particles.dp=abc"], "particles.dp"),
    ("negative-dp", ["--set", "particles.dp=-0.004"], "particles.dp"),
    ("missing-motion-file", ["--set", 'motion.roll_table.file="no_such_motion.dat"'],
     "motion.roll_table.file"),
    ("thin-wall", ["--set", "tank.wall_layers=2"], "tank.wall_layers"),
]


def _check_one_line_error(r, name):
    assert r.returncode == 2, (r.returncode, r.stdout[-500:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert name in lines[0], lines[0]


@pytest.mark.parametrize("args,name", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_info(args, name):
    _check_one_line_error(parsph("info", RUNS / "spheric10.toml", *args), name)


def test_missing_case_file(tmp_path):
    missing = tmp_path / "no_such_case.toml"
    _check_one_line_error(parsph("info", missing), "no_such_case.toml")
    _check_one_line_error(parsph("run", missing, "-o", tmp_path / "out"), "no_such_case.toml")


@pytest.mark.parametrize("args,name", [BAD[0][1:], BAD[4][1:]], ids=["unknown-key",
                                                                      "missing-motion-file"])
def test_bad_input_run(tmp_path, args, name):
    # `run` reports the same errors the same way (the motion file is only opened when
    # the solver is set up, after the output directory exists)
    _check_one_line_error(parsph("run", RUNS / "spheric10.toml", "-o", tmp_path / "o",
                                 *args), name)


def test_output_path_that_is_a_file(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("not a directory")
    _check_one_line_error(parsph("run", RUNS / "hydrostatic.toml", "-o", f), "-o")
    assert f.read_text() == "not a directory"


# ------------------------------------------------------------------------------------
# parsph run / diff / determinism
# ------------------------------------------------------------------------------------

TINY = ["--set", "time.max_steps=30"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("cli_runs")
    out = {}
    for name, extra in (("a", []), ("b", []), ("delta", ["--set", "scheme.delta=0.05"])):
        d = base / name
        r = parsph("run", RUNS / "hydrostatic.toml", "-o", d, *TINY, *extra)
        assert r.returncode == 0, r.stderr
        assert "Traceback" not in r.stderr
        out[name] = d
    return out


def test_run_writes_outputs(runs):
    d = runs["a"]
    for f in ("run.toml", "log.txt", "timeseries.h5", "final.h5"):
        assert (d / f).is_file(), f
    assert (d / "fields").is_dir()
    assert (d / "fields" / "index.json").is_file()
    assert list((d / "fields").glob("fields_*.h5"))
    # run.toml is the resolved case: loading it back gives the same case (30 steps)
    from parsph.config import load_case
    case = load_case(d / "run.toml")
    assert case.time.max_steps == 30 and case.case.name == "hydrostatic"
    with h5py.File(d / "final.h5") as h:
        assert int(h.attrs["step"]) == 30
        assert h["particles/pos"].shape == (1250 + 472, 2)
    assert "done:" in (d / "log.txt").read_text()


def test_diff_self_is_bit_identical(runs):
    f = runs["a"] / "final.h5"
    r = parsph("diff", f, f)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "bit-identical" in r.stdout


def test_two_runs_are_bit_identical(runs):
    fa, fb = runs["a"] / "final.h5", runs["b"] / "final.h5"
    r = parsph("diff", fa, fb)
    assert r.returncode == 0, r.stdout
    assert "bit-identical" in r.stdout
    # independently of `diff`: every particle field equal bit for bit (NaN-free)
    with h5py.File(fa) as a, h5py.File(fb) as b:
        assert set(a["particles"]) == set(b["particles"])
        for k in a["particles"]:
            x, y = a["particles"][k][()], b["particles"][k][()]
            assert x.dtype == y.dtype and np.array_equal(x, y), k
        assert a.attrs["time"] == b.attrs["time"]


def test_changed_key_differs(runs):
    fa, fc = runs["a"] / "final.h5", runs["delta"] / "final.h5"
    r = parsph("diff", fa, fc)
    assert r.returncode == 1, r.stdout
    assert "DIFFERENT" in r.stdout
    # the density-diffusion coefficient changes the densities (and hence the rest)
    with h5py.File(fa) as a, h5py.File(fc) as c:
        assert not np.array_equal(a["particles/rho"][()], c["particles/rho"][()])
        np.testing.assert_array_equal(a["particles/gid"][()], c["particles/gid"][()])


def test_diff_missing_file_is_clean_error(tmp_path, runs):
    r = parsph("diff", runs["a"] / "final.h5", tmp_path / "nothing.h5")
    _check_one_line_error(r, "nothing.h5")
