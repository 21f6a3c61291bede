"""Tests for parsph.motion (roll table, harmonics, rigid tank motion)."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from parsph.motion import Harmonic, RollTable, TankMotion, _least_squares

TABLE = Path(__file__).resolve().parents[1] / "runs" / "data" / "SPHERIC10_roll_motion.dat"
PIVOT = (0.0, 0.254)   # arbitrary pivot used by the kinematic tests


@pytest.fixture(scope="module")
def table():
    if not TABLE.exists():
        pytest.skip(f"roll table {TABLE} not present")
    return RollTable.from_file(TABLE, after_end="fit", fit_from=1.0)


# ------------------------------------------------------------------ roll table
def test_table_shape(table):
    assert table.times.size == 167001
    assert table.times[0] == 0.0
    assert table.times[-1] == pytest.approx(8.35, abs=1e-12)
    assert np.degrees(np.abs(table.angles).max()) == pytest.approx(4.05, abs=0.05)


def test_table_interpolation_exact_at_nodes(table):
    idx = np.array([0, 1, 17, 20000, 100000, 166999, 167000])
    np.testing.assert_array_equal(table.theta(table.times[idx]), table.angles[idx])
    # midpoint is the mean of its nodes
    i = 54321
    tm = 0.5 * (table.times[i] + table.times[i + 1])
    assert table.theta(tm) == pytest.approx(0.5 * (table.angles[i] + table.angles[i + 1]),
                                            rel=1e-12, abs=1e-15)
    assert table.theta(-1.0) == table.angles[0]


def test_table_fit_matches_benchmark(table):
    # published: theta ~ 3.983 deg sin(3.8394 t - 0.654) - 0.030 deg
    assert math.degrees(table.fit_amplitude) == pytest.approx(3.983, abs=0.02)
    assert table.fit_omega == pytest.approx(3.8394, rel=2e-3)
    assert table.fit_phase == pytest.approx(-0.654, abs=0.01)
    assert math.degrees(table.fit_offset) == pytest.approx(-0.030, abs=0.01)
    assert math.degrees(table.fit_rms) < 0.1
    # after the end the fit is used, and joins the table to within the residual
    t_end = table.t_end
    assert table.theta(t_end + 0.5) == pytest.approx(float(table.fit_value(t_end + 0.5)))
    assert abs(table.theta(t_end + 1e-9) - table.theta(t_end)) < math.radians(0.2)


def test_least_squares_recovers_a_sine_and_a_line():
    # noise-free data: the normal equations from exact sums give the coefficients to
    # rounding (well-conditioned columns: about seven periods of a sine, a cosine and 1)
    t = np.linspace(1.0, 8.35, 147001)
    sin_wt, cos_wt = np.sin(3.84 * t), np.cos(3.84 * t)
    y = 0.0695 * sin_wt - 0.0421 * cos_wt - 5.2e-4
    coef = _least_squares([sin_wt, cos_wt, np.ones_like(t)], y)
    np.testing.assert_allclose(coef, [0.0695, -0.0421, -5.2e-4], rtol=1e-11, atol=1e-14)
    slope, intercept = _least_squares([t, np.ones_like(t)], 2.5 * t - 1.0)
    assert slope == pytest.approx(2.5, rel=1e-13) and intercept == pytest.approx(-1.0, rel=1e-12)
    with pytest.raises(ValueError, match="linearly dependent"):
        _least_squares([t, 2.0 * t], y)


def test_table_fit_is_the_same_whatever_the_blas_threads():
    """Every rank of a run, and every restart, fits the table for itself: the fit must have
    the same bits however many BLAS threads the process gets (a rank bound to one core gets
    one). With LAPACK's least squares it did not, and a chain of Slurm jobs continued past
    the table's end parted from the uninterrupted run at t = 8.35 s."""
    code = ("import sys; from parsph.motion import RollTable; "
            "print([x.hex() for x in RollTable.from_file(sys.argv[1], after_end='fit').fit()])")
    fits = [subprocess.run([sys.executable, "-c", code, str(TABLE)], capture_output=True,
                           text=True, check=True,
                           env=dict(os.environ, OPENBLAS_NUM_THREADS=str(n),
                                    OMP_NUM_THREADS=str(n))).stdout
            for n in (1, 2)]
    assert fits[0] == fits[1] and fits[0].startswith("['0x"), fits


def test_table_hold():
    rt = RollTable([0.0, 1.0, 2.0], [0.0, 2.0, -1.0])
    assert rt.theta(5.0) == pytest.approx(math.radians(-1.0))
    assert rt.theta(-5.0) == 0.0
    th, om, al = rt.angle(10.0)
    assert om == 0.0 and al == 0.0
    assert rt.fit_amplitude is None


def test_table_omega_integrates_to_theta(table):
    t = np.linspace(0.0, 8.0, 160001)
    _, om, _ = table.angle(t)
    integral = np.trapezoid(om, t) if hasattr(np, "trapezoid") else np.trapz(om, t)
    assert abs(integral - (table.theta(8.0) - table.theta(0.0))) < 1e-3


def test_table_alpha_consistent_with_fit(table):
    # the smoothed acceleration follows -omega^2 theta of the fitted sine
    t = np.linspace(3.0, 8.0, 501)
    _, _, al = table.angle(t)
    expected = -table.fit_omega ** 2 * (table.fit_value(t) - table.fit_offset)
    rms = np.sqrt(np.mean((al - expected) ** 2))
    assert rms < 0.1 * table.fit_omega ** 2 * table.fit_amplitude


def test_table_from_file_separators(tmp_path):
    for sep in ("\t", "  ", ";", ","):
        f = tmp_path / "t.dat"
        f.write_text("# Time;Degrees\n\n" + "\n".join(
            f"{t}{sep}{a}" for t, a in [(0, 0), (0.5, 1.0), (1.0, -2.0)]) + "\n")
        rt = RollTable.from_file(f)
        np.testing.assert_allclose(rt.angles, np.radians([0, 1.0, -2.0]))


def test_table_from_file_errors(tmp_path):
    f = tmp_path / "bad.dat"
    f.write_text("#Time;Degrees\n0\t0\n0.1\t1\n0.1\t2\n")
    with pytest.raises(ValueError, match=r"bad\.dat.*line 4"):
        RollTable.from_file(f)
    f.write_text("#h\n0\t0\n0.1\tabc\n")
    with pytest.raises(ValueError, match=r"bad\.dat.*line 3"):
        RollTable.from_file(f)
    with pytest.raises(ValueError, match="missing"):
        RollTable.from_file(tmp_path / "missing.dat")
    with pytest.raises(ValueError, match="after_end"):
        RollTable([0, 1], [0, 1], after_end="wrap")
    with pytest.raises(ValueError, match="derivative_step"):
        RollTable([0, 1], [0, 1], derivative_step=0)


# -------------------------------------------------------------------- harmonic
@pytest.mark.parametrize("ramp", [0.0, 2.0])
def test_harmonic_derivatives(ramp):
    h = Harmonic(0.07, 1.3, phase=0.4, ramp_periods=ramp)
    w = 2 * math.pi / 1.3
    d = 1e-4
    for t in (0.37, 1.1, 2.0, 2.9, 4.4):
        f, f1, f2 = h.evaluate(t)
        fp, fm = h(t + d), h(t - d)
        assert abs((fp - fm) / (2 * d) - f1) < 1e-6 * h.amplitude * w
        assert abs((fp - 2 * f + fm) / d ** 2 - f2) < 1e-6 * h.amplitude * w * w
        # array path agrees with scalar path
        fa = [float(v[0]) for v in h.evaluate(np.array([t]))]
        np.testing.assert_allclose(fa, [f, f1, f2], rtol=1e-14, atol=1e-16)


def test_harmonic_ramp_c1():
    h = Harmonic(1.0, 2.0, ramp_periods=1.5)
    tau = 3.0
    eps = 1e-9
    r_lo, r1_lo, _ = h.ramp(tau - eps)
    r_hi, r1_hi, _ = h.ramp(tau + eps)
    assert abs(r_lo - r_hi) < 1e-12 and abs(r1_lo - r1_hi) < 1e-8
    r0, r10, _ = h.ramp(0.0)
    assert r0 == 0.0 and r10 == 0.0
    assert h.ramp(-1.0) == (0.0, 0.0, 0.0)
    f_lo, f1_lo, _ = h.evaluate(tau - eps)
    f_hi, f1_hi, _ = h.evaluate(tau + eps)
    assert abs(f_lo - f_hi) < 1e-8 and abs(f1_lo - f1_hi) < 1e-7


def test_harmonic_bad():
    with pytest.raises(ValueError, match="period"):
        Harmonic(1.0, 0.0)
    with pytest.raises(ValueError, match="ramp_periods"):
        Harmonic(1.0, 1.0, ramp_periods=-1)


# ---------------------------------------------------------------- tank motion
def harmonic_motion():
    return TankMotion(pivot=PIVOT,
                      roll=Harmonic(math.radians(4.0), 1.63, phase=0.2, ramp_periods=1.0),
                      sway=Harmonic(0.02, 1.1, phase=0.7),
                      heave=Harmonic(0.01, 0.9, ramp_periods=0.5))


def test_static_motion():
    m = TankMotion()
    assert not m.is_moving
    X = np.array([[0.1, 0.2], [-0.3, 0.05]])
    x, v, a = m.place(X, 3.0)
    np.testing.assert_array_equal(x, X)
    assert not v.any() and not a.any()
    assert harmonic_motion().is_moving


def test_rotation_preserves_pivot_distance():
    m = TankMotion(pivot=PIVOT, roll=Harmonic(0.3, 2.0))
    rng = np.random.default_rng(1)
    X = rng.uniform(-0.5, 0.5, (50, 2))
    r0 = np.hypot(*(X - PIVOT).T)
    for t in (0.1, 0.7, 1.3):
        x, _, _ = m.place(X, t)
        np.testing.assert_allclose(np.hypot(*(x - PIVOT).T), r0, rtol=0, atol=1e-12)


def test_roll_direction_convention():
    m = TankMotion(pivot=(0.0, 0.0), roll=Harmonic(0.1, 4.0))   # theta > 0 for t in (0, 2)
    assert m.angle(1.0)[0] > 0
    x, _, _ = m.place(np.array([[0.45, 0.0], [-0.45, 0.0]]), 1.0)
    assert x[0, 1] > 0 and x[1, 1] < 0
    th = m.angle(1.0)[0]
    np.testing.assert_allclose(x[0], [0.45 * math.cos(th), 0.45 * math.sin(th)], atol=1e-15)


def test_no_drift_after_many_calls():
    m = harmonic_motion()
    X = np.array([[0.45, 0.0]])
    # 10^5 calls over 10 s of motion: any state carried between calls would show
    dt = 1e-4
    for i in range(100_000):
        x, v, a = m.place(X, i * dt)
    t_last = 99_999 * dt
    x_direct, v_direct, a_direct = harmonic_motion().place(X, t_last)
    np.testing.assert_array_equal(x, x_direct)
    np.testing.assert_array_equal(v, v_direct)
    np.testing.assert_array_equal(a, a_direct)


@pytest.mark.parametrize("t", [0.4, 1.2, 2.5, 3.7])
def test_place_derivatives(t):
    m = harmonic_motion()
    X = np.array([[0.45, 0.0], [-0.45, 0.508], [0.1, 0.3]])
    h = 1e-4
    xp, _, _ = m.place(X, t + h)
    x0, v, a = m.place(X, t)
    xm, _, _ = m.place(X, t - h)
    v_fd = (xp - xm) / (2 * h)
    a_fd = (xp - 2 * x0 + xm) / h ** 2
    np.testing.assert_allclose(v_fd, v, rtol=0, atol=1e-4 * np.abs(v).max())
    np.testing.assert_allclose(a_fd, a, rtol=0, atol=1e-4 * np.abs(a).max())


def test_table_motion_derivatives(table):
    # with a table roll, v and a are consistent with the table's own omega, alpha
    m = TankMotion(pivot=PIVOT, roll_table=table)
    X = np.array([[0.45, 0.0]])
    t = 5.0
    _, v, a = m.place(X, t)
    th, om, al = table.angle(t)
    d = X[0] - PIVOT
    c, s = math.cos(th), math.sin(th)
    Rd = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
    np.testing.assert_allclose(v[0], om * np.array([-Rd[1], Rd[0]]), atol=1e-14)
    np.testing.assert_allclose(a[0], al * np.array([-Rd[1], Rd[0]]) - om ** 2 * Rd,
                               atol=1e-13)


def test_inverse_and_vectors():
    m = harmonic_motion()
    rng = np.random.default_rng(2)
    X = rng.uniform(-0.5, 0.5, (40, 2))
    for t in (0.0, 0.9, 2.2):
        x, _, _ = m.place(X, t)
        np.testing.assert_allclose(m.to_tank_frame(x, t), X, rtol=0, atol=1e-12)
        n = np.array([[0.0, 1.0], [1.0, 0.0]])
        rn = m.rotate_vectors(n, t)
        th = m.angle(t)[0]
        np.testing.assert_allclose(rn, [[-math.sin(th), math.cos(th)],
                                        [math.cos(th), math.sin(th)]], atol=1e-15)


def test_offset_shapes():
    s, sd, sdd = harmonic_motion().offset(1.0)
    assert s.shape == sd.shape == sdd.shape == (2,)
    s, sd, sdd = TankMotion(pivot=PIVOT, roll=Harmonic(0.1, 1.0)).offset(1.0)
    assert not (s.any() or sd.any() or sdd.any())


def test_tank_motion_bad():
    with pytest.raises(ValueError, match="pivot"):
        TankMotion(pivot=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="roll"):
        TankMotion(roll=0.1)
