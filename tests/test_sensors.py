"""The sensor model of a pressure probe (parsph.sensors, docs/theory.md §11.1): the face
quadratures against the disc's exact moments, the face's place on the wall, the moving
window against the exact mean of a known signal, and its checkpoint state. The model in a
run (a face across the free surface of still water) is in tests/test_physics.py; rank-count
invariance and exact restart with windowed probes in tests/test_mpi.py and
tests/test_restart.py (runs/spheric10.toml and runs/demo.toml carry such probes).
"""
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from parsph.case_setup import check_case_inputs
from parsph.config import load_case
from parsph.derivation import derive
from parsph.schema import CaseError, ProbeSection
from parsph.sensors import MovingWindows, chord_rule, disc_rule, face_value, probe_face

RUNS = Path(__file__).resolve().parents[1] / "runs"


@pytest.mark.parametrize("n", [2, 4, 8])
def test_chord_rule_is_the_mean_over_a_disc(n):
    # the mean over the unit disc of z^(2k): 1/4, 1/8, 5/64 for k = 1, 2, 3; odd powers 0.
    # The rule with n nodes is exact to degree 2n - 1.
    s, w = chord_rule(n)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    exact = {0: 1.0, 2: 0.25, 4: 0.125, 6: 5.0 / 64.0}
    for k, value in exact.items():
        if k <= 2 * n - 1:
            assert np.sum(w * s ** k) == pytest.approx(value, abs=1e-14), k
    assert np.sum(w * s ** 3) == pytest.approx(0.0, abs=1e-15)
    # a uniform weighting of the line would give 1/3 for z^2: the chords must weight it
    assert abs(np.sum(w * s ** 2) - 1.0 / 3.0) > 0.05


def test_disc_rule_is_the_mean_over_a_disc():
    uv, w = disc_rule(3, 8)
    u, v = uv[:, 0], uv[:, 1]
    assert np.all(u * u + v * v < 1.0)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    r2 = u * u + v * v
    # mean over the unit disc: r^2 -> 1/2, r^4 -> 1/3, u^2 -> 1/4, u^2 v^2 -> 1/24
    assert np.sum(w * r2) == pytest.approx(0.5, abs=1e-14)
    assert np.sum(w * r2 ** 2) == pytest.approx(1.0 / 3.0, abs=1e-14)
    assert np.sum(w * u ** 2) == pytest.approx(0.25, abs=1e-14)
    assert np.sum(w * u ** 2 * v ** 2) == pytest.approx(1.0 / 24.0, abs=1e-14)
    assert np.sum(w * u) == pytest.approx(0.0, abs=1e-15)


def with_probes(case, *probes):
    return dataclasses.replace(case, probes=tuple(probes))


def test_face_lies_on_the_wall_and_offset_moves_it_in():
    case = load_case(RUNS / "spheric10.toml")
    h = derive(case).h
    face = probe_face(case, 2, h)                       # sensor1_sensor: 2 mm face
    assert np.allclose(face.points[:, 0], -0.45)        # on the left wall's surface
    assert face.points[:, 1].min() > 0.092 and face.points[:, 1].max() < 0.094
    assert np.sum(face.weights * face.points[:, 1]) == pytest.approx(0.093, abs=1e-15)
    peers = probe_face(case, 1, h)                      # 1.5 h into the fluid
    assert peers.points.shape == (1, 2) and not peers.include_walls
    assert peers.points[0] == pytest.approx([-0.45 + 1.5 * h, 0.093], abs=1e-15)
    # 3-D: a disc in the plane of the left wall, centred on the probe
    case3 = load_case(RUNS / "spheric10_3d.toml")
    face3 = probe_face(case3, 2, derive(case3).h)
    assert np.allclose(face3.points[:, 0], -0.45)
    centre = np.array([case3.probes[2].y, 0.093])
    r = np.hypot(*(face3.points[:, 1:] - centre).T)
    assert r.max() < 0.001 and r.max() > 0.0005
    assert np.sum(face3.weights[:, None] * face3.points[:, 1:], axis=0) == pytest.approx(
        centre, abs=1e-15)


def test_face_on_a_round_wall_faces_the_centre():
    case = load_case(RUNS / "circular_tank.toml")
    cx, cz = case.tank.centre
    R = case.tank.radius
    case = with_probes(case, ProbeSection(name="bottom", x=cx, y=0.0, z=cz - R,
                                          diameter=0.02, offset_h=1.0))
    face = probe_face(case, 0, derive(case).h)
    h = derive(case).h
    assert np.allclose(face.points[:, 1], cz - R + h)   # lifted h off the bottom
    assert face.points[:, 0].min() == pytest.approx(cx - 0.01 * math.cos(
        math.pi / (len(face.weights) + 1)), abs=1e-12)


def test_face_away_from_a_wall_is_an_error():
    case = load_case(RUNS / "hydrostatic.toml")
    bad = with_probes(case, *case.probes[:1],
                      dataclasses.replace(case.probes[1], diameter=0.01))
    with pytest.raises(CaseError, match=r"probes\[1\] \(mid\): diameter and offset_h need "
                                        r"the probe on a tank wall.*0\.25 m away"):
        check_case_inputs(bad)


def test_negative_diameter_is_an_error(tmp_path):
    with pytest.raises(CaseError, match=r"probes\[0\]\.diameter"):
        _case_with_probe(tmp_path, "diameter = -0.01")


def _case_with_probe(tmp_path, line):
    text = (RUNS / "hydrostatic.toml").read_text().replace(
        'name = "bottom"\nx = 0.5\nz = 0.0\n', f'name = "bottom"\nx = 0.5\nz = 0.0\n{line}\n')
    path = tmp_path / "case.toml"
    path.write_text(text)
    return load_case(path)


def test_face_value_counts_dry_points_as_no_load():
    w = np.array([0.25, 0.5, 0.25])
    assert face_value(np.array([100.0, np.nan, 300.0]), w) == 100.0
    assert math.isnan(face_value(np.full(3, np.nan), w))
    assert face_value(np.array([7.0]), np.ones(1)) == 7.0


def run_signal(windows, signal, t_end, rng, t_start=0.0, state=None):
    """Feed `signal` at the midpoints of steps of random length (0.5-1.5e-4 s)."""
    mw = MovingWindows([f"p{i}" for i in range(len(windows))], windows, t_start)
    if state is not None:
        mw.restore(json.loads(json.dumps(state)))
    t = mw.rows[-1][0]
    means = []
    while t < t_end:
        dt = rng.uniform(0.5e-4, 1.5e-4)
        mw.add(t, dt, [signal(t + 0.5 * dt)] * len(windows))
        t += dt
        means.append((t, mw.means()))
    return mw, means


def test_moving_window_is_the_mean_of_the_signal():
    # p(t) = a + b sin(w t): its mean over [t - W, t] is a + b (cos w(t-W) - cos wt)/(w W);
    # before t = W, over [0, t]. Two errors: the midpoint rule, b (w dt)^2 / 24, and the
    # linear interpolation of the running integral at t - W inside a step, up to
    # |p'| dt^2 / (8 W) = b w dt^2 / (8 W) (dt <= 1.5e-4 s here).
    a, b, omega, dt_max = 1000.0, 5000.0, 2 * math.pi * 20.0, 1.5e-4
    widths = [0.005, 0.0005]
    rng = np.random.default_rng(17)
    _, means = run_signal(widths, lambda t: a + b * math.sin(omega * t), 0.05, rng)
    for j, width in enumerate(widths):
        worst = 0.0
        for t, values in means:
            t0 = max(t - width, 0.0)
            exact = a + b * (math.cos(omega * t0) - math.cos(omega * t)) / (omega * (t - t0))
            worst = max(worst, abs(values[j] - exact))
        bound = b * (omega * dt_max) ** 2 / 24 + b * omega * dt_max ** 2 / (8 * width)
        print(f"\nmoving window {width:g} s: max |error| = {worst:.3g} Pa (bound "
              f"{bound:.3g} Pa) of an amplitude of {b:g} Pa")
        assert worst < bound


def test_moving_window_of_a_dry_probe():
    rng = np.random.default_rng(3)
    # wet (1 kPa) until 0.01 s, then dry: the 5 ms mean falls to 0 and turns NaN once the
    # whole window is dry
    mw, means = run_signal([0.005], lambda t: 1000.0 if t < 0.01 else math.nan, 0.02, rng)
    t = np.array([m[0] for m in means])
    v = np.array([m[1][0] for m in means])
    assert np.allclose(v[t < 0.0099], 1000.0, rtol=1e-12)
    mid = (t > 0.0115) & (t < 0.0135)
    assert np.all((v[mid] > 0.0) & (v[mid] < 1000.0))
    assert np.all(np.isnan(v[t > 0.0152]))


def test_moving_window_state_continues_bit_for_bit():
    signal = lambda t: 3000.0 * math.sin(50.0 * t) ** 2   # noqa: E731
    whole, means_whole = run_signal([0.005, 0.002], signal, 0.03, np.random.default_rng(5))
    rng = np.random.default_rng(5)
    first, _ = run_signal([0.005, 0.002], signal, 0.015, rng)
    # the history the longest window needs, and no more than a step beyond it
    assert first.rows[1][0] > first.rows[-1][0] - 0.005 >= first.rows[0][0]
    second, means_second = run_signal([0.005, 0.002], signal, 0.03, rng,
                                      state=first.state())
    tail = [m for m in means_whole if m[0] > first.rows[-1][0]]
    assert len(tail) == len(means_second)
    for (ta, ma), (tb, mb) in zip(tail, means_second):
        assert ta == tb and ma == mb
    with pytest.raises(ValueError, match="windowed probes"):
        MovingWindows(["p0"], [0.005]).restore(first.state())
