"""The analysis layer: the peak finder and the drift numbers on signals with known answers,
checkpoints read back through xarray against the in-run time series, and the analysis
scripts on a short real run."""
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from faults import run_watched

from parsph.analysis import (SPHERIC10_IMPACTS, checkpoint_diagnostics, drift, impact_peaks,
                             impact_summary, impulse, nearest_neighbour_distance,
                             open_checkpoints, open_run, read_pressure_csv, ringing,
                             rotation_about, sample_rows, window_stats)
from parsph.config import load_case
from parsph.simulation import Run

ROOT = Path(__file__).resolve().parent.parent
EXPERIMENT = ROOT / "runs" / "data" / "SPHERIC10_lateral_water_pressure_sorted.csv"


def test_impact_peaks_of_known_pulses():
    t = np.arange(0.0, 8.0, 1e-3)
    p = np.zeros_like(t)
    for tk, pk in ((2.4, 3000.0), (4.0, 5000.0)):
        p += pk * np.exp(-((t - tk) / 0.01) ** 2)
    p[(t > 5.5) & (t < 6.0)] = np.nan
    (t1, p1), (t2, p2), (t3, p3) = impact_peaks(t, p, [2.375, 4.067, 5.75])
    assert abs(t1 - 2.4) < 1e-9 and abs(p1 - 3000.0) < 1e-6
    assert abs(t2 - 4.0) < 1e-9 and abs(p2 - 5000.0) < 1e-6
    assert 5.5 <= t3 <= 6.0 or np.isnan(t3)     # only the NaN gap and zeros in that window
    assert np.isnan(impact_peaks(t, p, [20.0])[0][1])
    # a record that stops inside the search window has not finished the impact: its
    # largest sample so far (here the rising flank of the 5 kPa pulse) is not a peak
    early = t < 3.99
    assert np.isnan(impact_peaks(t[early], p[early], [4.0])[0][1])


def test_experiment_peaks_are_the_documented_ones():
    t, p = read_pressure_csv(EXPERIMENT)
    for (te, pe), (tp, pp) in zip(SPHERIC10_IMPACTS, impact_peaks(t, p, [x for x, _ in
                                                                        SPHERIC10_IMPACTS])):
        assert abs(tp - te) < 0.003, (te, tp)        # docs/benchmarks.md §1, to its 3 decimals
        assert abs(pp - pe) < 0.006 * pe, (pe, pp)


def test_impact_summary_of_the_experiment_itself_and_of_part_of_it():
    """The experiment against itself: every impulse ratio exactly 1 and every peak its
    documented value; twice the experiment: ratios 2; a record that stops between impacts 2
    and 3 reports impacts 1 and 2 only, and a 140 ms window it has not finished as NaN."""
    t, p = read_pressure_csv(EXPERIMENT)
    for (te, pe), (tr, pr, ratio, impulses) in zip(SPHERIC10_IMPACTS,
                                                   impact_summary(t, p, t, p)):
        assert abs(tr - te) < 0.003 and ratio == pytest.approx(1.0, abs=0.006)
        assert impulses == [1.0, 1.0]
    for (_, pe), (_, pr, ratio, impulses) in zip(SPHERIC10_IMPACTS,
                                                 impact_summary(t, 2 * p, t, p)):
        assert ratio == pytest.approx(2.0, abs=0.012)
        assert impulses == [pytest.approx(2.0, rel=1e-12)] * 2
    stop = SPHERIC10_IMPACTS[1][0] + 0.26            # past impact 2's search window
    part = t <= stop
    rows = impact_summary(t[part], p[part], t, p)
    assert [np.isnan(r[1]) for r in rows] == [False, False, True, True]
    assert rows[1][3] == [1.0, 1.0] and np.isnan(rows[2][3]).all()
    short = t <= SPHERIC10_IMPACTS[1][0] + 0.1       # inside impact 2's search window,
    rows = impact_summary(t[short], p[short], t, p)  # past its 40 ms impulse, not its 140
    assert not np.isnan(rows[0][1]) and np.isnan(rows[1][1])
    assert rows[1][3][0] == 1.0 and np.isnan(rows[1][3][1])


def test_sample_rows_of_a_jittered_record():
    # rows every ~1 ms (a step never lands exactly on the output time): sampling every 10 ms
    # keeps the first row at or after each multiple, and a pulse narrower than 10 ms is
    # caught at its top by one phase and missed by another
    rng = np.random.default_rng(7)
    t = np.arange(1001) * 1e-3 + rng.uniform(0.0, 2e-5, 1001)
    t[0] = 0.0
    idx = sample_rows(t, 0.01)
    assert np.array_equal(idx, np.arange(0, 1001, 10))
    idx = sample_rows(t, 0.01, phase=0.005)
    assert np.array_equal(idx, np.arange(5, 1001, 10))
    pulse = np.exp(-((t - 0.5) / 0.002) ** 2)
    assert pulse[sample_rows(t, 0.01)].max() == pytest.approx(1.0, abs=1e-3)
    assert pulse[sample_rows(t, 0.01, phase=0.005)].max() < 0.01


def test_ringing_of_a_known_oscillation():
    # a 30 ms, 1 kPa oscillation on a slow 2 kPa load, sampled every 1 ms for 0.3 s, with
    # a dry stretch: rms 1/sqrt(2) kPa, period 30 ms (spectral resolution 1/0.3 s = 3.3 Hz)
    t = np.arange(0.0, 0.3, 1e-3)
    p = 2000.0 * np.sin(2 * np.pi * t / 1.6) + 1000.0 * np.sin(2 * np.pi * t / 0.03)
    p[100:110] = np.nan
    rms, period = ringing(t, p, 0.0, 0.3)
    assert rms == pytest.approx(1000.0 / np.sqrt(2), rel=0.05)
    assert period == pytest.approx(0.03, rel=0.1)
    rms_quiet, _ = ringing(t, 2000.0 * np.sin(2 * np.pi * t / 1.6), 0.0, 0.3)
    assert rms_quiet < 0.02 * rms                  # the slow load is not counted as ringing
    assert np.isnan(ringing(t, p, 0.5, 0.6)[0])    # nothing in the window
    assert np.isnan(ringing(t, p, 0.1, 0.5)[0])    # a window the record stops inside


def test_impulse_of_a_known_pulse():
    # a half-sine pulse of 4 kPa over 20 ms: 4000 * 0.02 * 2 / pi = 50.93 Pa s (trapezoids
    # of 0.1 ms: a relative error of about (pi dt / T)^2 / 12 = 2e-5); a dry
    # (NaN) stretch outside it adds nothing
    t = np.arange(0.0, 0.1, 1e-4)
    p = np.where((t >= 0.03) & (t <= 0.05), 4000.0 * np.sin(np.pi * (t - 0.03) / 0.02), 0.0)
    p[t > 0.08] = np.nan
    assert impulse(t, p, 0.0, 0.1) == pytest.approx(4000.0 * 0.02 * 2 / np.pi, rel=1e-4)
    assert impulse(t, p, 0.0, 0.04) == pytest.approx(4000.0 * 0.02 / np.pi, rel=1e-4)
    assert np.isnan(impulse(t, p, 0.2, 0.3))
    # the record ends at 0.0999 s: a window to 0.15 s is not measured (a run still on its
    # way), though the whole pulse lies in the part it has
    assert np.isnan(impulse(t, p, 0.0, 0.15))


def test_rotation_about_of_solid_and_still_liquids():
    # a disc of particles in solid rotation at 2 rad/s about (0.1, 0.2): L / L_solid = 1 and
    # u_theta = omega r in every ring; at rest 0; and a liquid turning at half the rate: 0.5
    rng = np.random.default_rng(3)
    r = 0.05 * np.sqrt(rng.uniform(0.0, 1.0, 4000))
    phi = rng.uniform(0.0, 2 * np.pi, 4000)
    d = np.c_[r * np.cos(phi), r * np.sin(phi)]
    pos = d + [0.1, 0.2]
    turning = 2.0 * np.c_[-d[:, 1], d[:, 0]]
    mass = rng.uniform(0.5, 1.5, 4000)
    ratio, x, u = rotation_about((0.1, 0.2), pos, turning, mass, 2.0, 0.05)
    assert ratio == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(u, x, rtol=1e-12)
    assert np.all((x > 0.0) & (x < 1.0)) and len(x) == 10
    assert rotation_about((0.1, 0.2), pos, 0.0 * turning, mass, 2.0, 0.05)[0] == 0.0
    assert rotation_about((0.1, 0.2), pos, 0.5 * turning, mass, 2.0, 0.05)[0] == \
        pytest.approx(0.5, rel=1e-12)


def test_drift_of_known_series():
    t = np.linspace(0.0, 50.0, 501)
    ds = xr.Dataset({"volume": ("time", 2.0 * (1 + 1e-3 * t / 50)),
                     "kernel_density_mean": ("time", 1.0 - 0.023 * t / 50),
                     "potential_energy": ("time", 10.0 * (1 + 0.8 * t / 50)),
                     "kinetic_energy": ("time", 0.5 + 0 * t)}, coords={"time": t})
    d = drift(ds)
    assert d["t_end"] == 50.0
    assert d["volume"] == pytest.approx(1e-3, rel=1e-12)
    assert d["kernel_density"] == pytest.approx(-0.023, rel=1e-12)
    assert d["potential_energy"] == pytest.approx(0.8, rel=1e-12)
    assert d["kinetic_energy_over_ep0"] == pytest.approx(0.05, rel=1e-12)
    # means over the last 5 s (45-50 s, 51 samples): the linear drifts at t = 47.5 s
    assert d["kernel_density_late"] == pytest.approx(-0.023 * 47.5 / 50, rel=1e-12)
    assert d["potential_energy_late"] == pytest.approx(0.8 * 47.5 / 50, rel=1e-12)
    # an oscillation of whole periods in the window leaves the late mean alone
    ds["potential_energy"] = ds.potential_energy + 0.3 * np.sin(2 * np.pi * t / 0.5)
    assert drift(ds)["potential_energy_late"] == pytest.approx(0.8 * 47.5 / 50, abs=1e-12)


def test_window_stats_of_known_series():
    # 0.01 s samples over [0, 12): windows [0, 5), [5, 10) of 500 samples and [10, 11.99]
    t = np.arange(1200) * 0.01
    ds = xr.Dataset({"kernel_density_mean": ("time", 1.0 - 1e-3 * t),
                     "potential_energy": ("time", 4.0 * (1 + 0.2 * np.sin(2 * np.pi * t))),
                     "elevation_centre": ("time", 0.15 + 0 * t),
                     "divu_rms_surface": ("time", 0.03 + 0.01 * np.cos(2 * np.pi * t))},
                    coords={"time": t})
    rows = window_stats(ds, 5.0)
    assert [(r["start"], r["end"]) for r in rows] == [(0.0, 5.0), (5.0, 10.0), (10.0, 11.99)]
    second = rows[1]
    assert second["kernel_density_mean"] == pytest.approx(1.0 - 1e-3 * 7.495, rel=1e-12)
    assert second["kernel_density_min"] == pytest.approx(1.0 - 1e-3 * 9.99, rel=1e-12)
    assert second["kernel_density_max"] == pytest.approx(1.0 - 1e-3 * 5.0, rel=1e-12)
    # five whole periods in a window: the oscillation of E_p averages out
    assert second["potential_energy_mean"] == pytest.approx(1.0, abs=1e-12)
    assert rows[2]["elevation_centre_mean"] == pytest.approx(0.15, rel=1e-12)
    assert second["divu_rms_surface_mean"] == pytest.approx(0.03, rel=1e-12)
    assert np.isnan(rows[0]["divu_rms_inner_mean"])          # not in this record
    assert rows[2]["kernel_density_min"] == pytest.approx(1.0 - 1e-3 * 11.99, rel=1e-12)
    # a run ending just past a window edge (10.00001 s) gets no one-row window
    ds2 = ds.isel(time=slice(0, 1001)).assign_coords(time=np.append(t[:1000], 10.00001))
    assert [(r["start"], r["end"]) for r in window_stats(ds2, 5.0)] == [(0.0, 5.0),
                                                                        (5.0, 10.00001)]


def test_nearest_neighbour_distance_of_lattices():
    rng = np.random.default_rng(3)
    i, j = np.meshgrid(np.arange(30), np.arange(40), indexing="ij")
    square = 0.005 * np.stack([i.ravel(), j.ravel()], axis=1)
    hexagonal = 0.004 * np.stack([i.ravel() + 0.5 * (j.ravel() % 2),
                                  np.sqrt(3) / 2 * j.ravel()], axis=1)
    for pos, spacing in ((square, 0.005), (hexagonal, 0.004)):
        order = rng.permutation(len(pos))           # chunk edges must not matter
        d = nearest_neighbour_distance(pos[order], chunk=97)
        np.testing.assert_allclose(d, spacing, rtol=1e-12)
    moved = square.copy()
    moved[5] = moved[6] + [0.0, 0.001]              # one pair 1 mm apart
    d = nearest_neighbour_distance(moved)
    assert d[5] == pytest.approx(0.001, rel=1e-9) and d[6] == pytest.approx(0.001, rel=1e-9)
    assert nearest_neighbour_distance(square[:1])[0] == np.inf


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """SPHERIC Test 10 at dp = 7.5 mm (runs/demo.toml), 300 steps, every scheme on, with
    checkpoints on the time-series schedule."""
    out = tmp_path_factory.mktemp("analysis") / "demo"
    case = load_case(ROOT / "runs" / "demo.toml", [
        'scheme.divergence="vem+"', "scheme.hpdc=true", "scheme.vcs=true",
        'scheme.shifting="ops"', "time.max_steps=300", "output.timeseries_every=0.01",
        "checkpoint.every_sim_time=0.01", "checkpoint.keep=10", "output.progress_every=1e9",
        "output.fields_every=0.02"])
    Run(case, out, echo=False).run()
    return out


def test_checkpoints_through_xarray_match_the_time_series(short_run):
    ts = open_run(short_run)
    ck = open_checkpoints(short_run)
    assert ck.sizes["time"] >= 4 and ck.sizes["xz"] == 2
    fluid = ck.kind.isel(time=0) == 0
    volume = (ck.mass / ck.rho).where(fluid).sum("gid")
    rows = ts.sel(time=ck.time)       # a checkpoint is written at a time-series row's step
    assert np.array_equal(rows.step.values, ck.step.values)
    # the same sum in gid order instead of (cell, gid) order: equal to round-off
    np.testing.assert_allclose(volume.values, rows.volume.values, rtol=1e-13)
    diag = checkpoint_diagnostics(short_run)
    for v in ("volume", "kernel_density_mean", "potential_energy", "kinetic_energy",
              "divu_rms", "pressure_sensor1", "pressure_sensor1_5ms"):
        np.testing.assert_allclose(diag[v].values, rows[v].values, rtol=1e-12, err_msg=v)


def analysis_script(script, *args):
    """analysis/<script> args..., for as long as it computes (no deadline)."""
    return run_watched([sys.executable, ROOT / "analysis" / script, *args],
                       cpu_is_progress=True)


def test_analysis_scripts_on_a_real_run(short_run, tmp_path):
    for script, outputs, options in (
            ("pressure.py", ["pressure.png", "pressure_peaks.md", "pressure_impulses.md",
                             "pressure_ringing.md", "pressure_peaks_sampled.md"],
             ["--sample-every", "0.01"]),
            ("drift.py", ["drift.png", "drift.md", "drift_windows.md"], []),
            ("sensor_readings.py", ["sensor_readings.md", "sensor_readings.png"], []),
            ("impact_study.py", ["impact_study.md", "impact_study.png"], [])):
        res = analysis_script(script, short_run, "-o", tmp_path, *options)
        assert res.returncode == 0, res.stderr
        for name in outputs:
            assert (tmp_path / name).stat().st_size > 0
    for field in ("divu", "kernel_density"):
        res = analysis_script("fields.py", short_run, short_run, "-o", tmp_path, "--field",
                              field, "--times", "0.02", "0.04")
        assert res.returncode == 0, res.stderr
        assert (tmp_path / f"fields_{field}.png").stat().st_size > 0
    res = analysis_script("arrangement.py", short_run, "-o", tmp_path, "--times", "0", "0.04")
    assert res.returncode == 0, res.stderr
    rows = (tmp_path / "arrangement.md").read_text().splitlines()[2:]
    # t = 0 is the initial square lattice: every inner nearest neighbour 1 dp away
    assert len(rows) == 2 and "| 0.00 |" in rows[0]
    assert [float(x) for x in rows[0].split("|")[4:7]] == [1.0, 1.0, 1.0]
    rep = tmp_path / "report"
    res = analysis_script("report.py", short_run, "-o", rep, "--divu-times", "0.02",
                          "--density-times", "0.04")
    assert res.returncode == 0, res.stderr
    text = (rep / "report.md").read_text()
    for figure in ("drift.png", "pressure.png", "fields_divu.png", "fields_kernel_density.png"):
        assert f"]({figure})" in text and (rep / figure).stat().st_size > 0
    # the run is one piece from t = 0 to its time.max_steps
    assert "| 1 | start | 1 | 0.000000 | 0 |" in text and "| done (time.max_steps) |" in text
    peaks = (tmp_path / "pressure_peaks.md").read_text().splitlines()
    assert len(peaks) == 2 + 4          # header + one row per impact (nan: run too short)
    sampled = (tmp_path / "pressure_peaks_sampled.md").read_text().splitlines()
    assert len(sampled) == 4 + 4 and sampled[-1].startswith("| δR-SPH-VEM+-HPDC-VCS-OPS")
    # demo.toml's two readings of Sensor 1 (the point and the 2 mm face over 5 ms), each
    # also every 10 ms, four impacts each (nan: the run is too short)
    readings = (tmp_path / "sensor_readings.md").read_text().splitlines()
    assert len(readings) == 4 + 2 * 2 * 4
    assert "sensor1_5ms: 2 mm face, fluid + walls, 5 ms mean, every 0.01 s" in readings[-1]
    assert readings[-1].count("(not reached)") == 1
    for table in tmp_path.glob("*.md"):     # an unmeasured cell is empty, never 'nan'
        assert re.search(r"\bnan\b", table.read_text()) is None, table.name
    study = (tmp_path / "impact_study.md").read_text().splitlines()
    assert len(study) == 4 + 1 and study[-1].count("(not reached)") == 4   # 300 steps
    assert "| 2-D | 7.5 | 15 | inviscid, free-slip |" in study[-1]
    table = (tmp_path / "drift.md").read_text().splitlines()
    assert len(table) == 3 and "δR-SPH-VEM+-HPDC-VCS-OPS" in table[2]
    res = analysis_script("drift.py", tmp_path / "missing", "-o", tmp_path)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
