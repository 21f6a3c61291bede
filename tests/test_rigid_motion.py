"""Tests for parsph.rigid_motion (prescribed rigid motion of a tank in 2-D and 3-D)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from parsph.motion import Harmonic, RollTable, TankMotion
from parsph.rigid_motion import RigidMotion

TIMES = (0.0, 0.137, 0.5, 1.3, 2.71, 4.0, 7.9)


def assert_bits(a, b):
    """Bitwise equality (shape, dtype and every byte, so -0.0 != 0.0)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    assert a.tobytes() == b.tobytes()


def roll_table():
    t = np.linspace(0.0, 3.0, 3001)
    return RollTable(t, 4.0 * np.sin(3.8 * t) * np.minimum(t, 1.0) + 0.3, after_end="fit",
                     fit_from=1.0)


def points(n, dim, seed=1):
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.5, 0.5, (n, dim)) * np.array([1.2, 0.6, 0.4][:dim]) + 0.1


def motion_3d():
    """Smooth harmonic rotations about all three axes plus translations along all three."""
    return RigidMotion(3, (0.1, -0.05, 0.2),
                       {"x": Harmonic(0.20, 1.7, 0.3),
                        "y": [Harmonic(0.15, 1.3, -0.4, ramp_periods=2.0),
                              Harmonic(0.05, 0.9, 1.0)],
                        "z": Harmonic(0.25, 2.3, 0.8)},
                       {"x": Harmonic(0.05, 1.1, 0.2), "y": Harmonic(-0.03, 1.9, 0.0),
                        "z": Harmonic(0.02, 0.7, 0.5, ramp_periods=1.0)})


def constant(deg):
    return RollTable([0.0, 100.0], [deg, deg])    # constant angle, zero rate


# ----------------------------------------------------------------- 2-D: TankMotion
@pytest.mark.parametrize("kind", ["table", "harmonic", "both", "translation_only"])
def test_2d_bitwise_equals_tank_motion(kind):
    table = roll_table()
    roll = Harmonic(math.radians(3.0), 1.6, 0.4, ramp_periods=1.5)
    sway = Harmonic(0.03, 1.6, 0.1, ramp_periods=1.0)
    heave = Harmonic(-0.02, 2.1, 0.7, ramp_periods=2.0)
    rt = {"table": table, "harmonic": None, "both": table, "translation_only": None}[kind]
    rh = {"table": None, "harmonic": roll, "both": roll, "translation_only": None}[kind]
    ref = TankMotion(pivot=(0.3, 0.254), roll_table=rt, roll=rh, sway=sway, heave=heave)
    srcs = [s for s in (rt, rh) if s is not None]
    rm = RigidMotion(2, (0.3, 0.254), {"y": srcs}, {"x": sway, "z": heave})
    X = points(777, 2)
    nrm = points(50, 2, seed=4)
    for t in TIMES + (3.5, 5.2):                   # 3.5, 5.2: past the table's end (fit)
        for got, want in zip(rm.place(X, t), ref.place(X, t)):
            assert_bits(got, want)
        x = ref.place(X, t)[0]
        assert_bits(rm.to_tank_frame(x, t), ref.to_tank_frame(x, t))
        assert_bits(rm.rotate_vectors(nrm, t), ref.rotate_vectors(nrm, t))
        assert_bits(rm.rotation(t), ref.rotation(t))
        assert rm.angles(t)["y"] == ref.angle(t)
        assert rm.angular_velocity(t) == ref.angle(t)[1]
    assert rm.is_moving and rm.dim == 2
    assert not RigidMotion(2, (0.0, 0.0), {}, {}).is_moving


# ------------------------------------------------------------- 3-D derivatives
def test_3d_derivatives_match_finite_differences():
    m = motion_3d()
    X = points(200, 3)
    h = 1e-4
    for t in (0.37, 1.3, 2.71, 4.4):               # off the ramps' kinks (t = 0, 0.7, 2.6)
        x, v, a = m.place(X, t)
        xp, xm = m.place(X, t + h)[0], m.place(X, t - h)[0]
        v_fd = (xp - xm) / (2 * h)
        a_fd = (xp - 2 * x + xm) / (h * h)
        # relative 1e-6 of the largest component (truncation ~ (w h)^2 / 12 ~ 1e-8)
        np.testing.assert_allclose(v, v_fd, rtol=1e-6, atol=1e-6 * np.abs(v).max())
        np.testing.assert_allclose(a, a_fd, rtol=1e-6, atol=1e-6 * np.abs(a).max())


def test_rotation_orthonormal():
    m = motion_3d()
    for t in TIMES:
        R = m.rotation(t)
        np.testing.assert_allclose(R @ R.T, np.eye(3), rtol=0, atol=1e-15)
        assert abs(np.linalg.det(R) - 1.0) < 1e-15


def test_single_axis_rotations_and_order():
    p = np.array([0.2, -0.1, 0.3])
    e = np.eye(3)
    cases = [("z", 0, 1),     # right-handed about z: +x -> +y
             ("x", 1, 2),     # right-handed about x: +y -> +z
             ("y", 0, 2)]     # 2-D roll convention: +x -> +z (raises the +x end)
    for axis, src, dst in cases:
        m = RigidMotion(3, p, {axis: constant(90.0)})
        x, v, a = m.place((p + e[src])[None, :], 1.0)
        np.testing.assert_allclose(x[0], p + e[dst], rtol=0, atol=1e-15)
        assert np.all(v == 0.0) and np.all(a == 0.0)
    # 90 deg by a Harmonic at its crest, with rate 0 and the exact centripetal term
    m = RigidMotion(3, p, {"z": Harmonic(math.pi / 2, 4.0)})
    x, v, a = m.place((p + e[0])[None, :], 1.0)
    np.testing.assert_allclose(x[0], p + e[1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(v[0], 0.0, rtol=0, atol=1e-15)
    alpha = -(math.pi / 2) * (2 * math.pi / 4.0) ** 2          # theta'' at the crest
    np.testing.assert_allclose(a[0], alpha * np.array([-1.0, 0.0, 0.0]), rtol=1e-15,
                               atol=1e-15)                        # alpha e_z x e_y
    # composition R_z R_y R_x: x first.  +y -(x by 90)-> +z -(z by 90)-> +z
    m = RigidMotion(3, p, {"x": constant(90.0), "z": constant(90.0)})
    np.testing.assert_allclose(m.place((p + e[1])[None, :], 0.5)[0][0], p + e[2],
                               rtol=0, atol=1e-15)
    # x then y: +y -(x by 90)-> +z -(y by 90, raising +x)-> -x
    m = RigidMotion(3, p, {"x": constant(90.0), "y": constant(90.0)})
    np.testing.assert_allclose(m.place((p + e[1])[None, :], 0.5)[0][0], p - e[0],
                               rtol=0, atol=1e-15)


def test_3d_y_rotation_equals_2d():
    table = roll_table()
    roll = Harmonic(math.radians(2.0), 1.3, 0.2, ramp_periods=1.0)
    sway, heave = Harmonic(0.04, 1.1), Harmonic(0.01, 0.8, 0.3, ramp_periods=2.0)
    m2 = RigidMotion(2, (0.3, 0.254), {"y": [table, roll]}, {"x": sway, "z": heave})
    m3 = RigidMotion(3, (0.3, 0.7, 0.254), {"y": [table, roll]}, {"x": sway, "z": heave})
    X3 = points(300, 3)
    X3[:150, 1] = 0.0                                   # half on y = 0, half off it
    for t in TIMES:
        r3 = m3.place(X3, t)
        r2 = m2.place(X3[:, [0, 2]], t)
        assert_bits(r3[0][:, [0, 2]], r2[0])            # positions: the same bits
        for g, w in zip(r3[1:], r2[1:]):                # v, a: to 1e-15 relative
            np.testing.assert_allclose(g[:, [0, 2]], w, rtol=0,
                                       atol=1e-15 * max(1.0, np.abs(w).max()))
        np.testing.assert_allclose(r3[0][:, 1], X3[:, 1], rtol=0, atol=1e-15)  # y unchanged
        assert np.all(r3[1][:, 1] == 0.0) and np.all(r3[2][:, 1] == 0.0)
        R3, R2 = m3.rotation(t), m2.rotation(t)
        assert_bits(R3[np.ix_([0, 2], [0, 2])], R2)
        w = m3.angular_velocity(t)
        assert w[0] == 0.0 and w[2] == 0.0 and w[1] == -m2.angular_velocity(t)


# ----------------------------------------------------------- rigid-body kinematics
def test_rigid_body_kinematics():
    m = motion_3d()
    X = points(100, 3)
    h = 1e-5
    for t in (0.37, 1.3, 2.71, 4.4):
        x, v, a = m.place(X, t)
        s, sd, sdd = m.offset(t)
        d = x - m.pivot - s
        w = m.angular_velocity(t)
        wdot = (m.angular_velocity(t + h) - m.angular_velocity(t - h)) / (2 * h)
        scale_v, scale_a = np.abs(v).max(), np.abs(a).max()
        np.testing.assert_allclose(v, np.cross(w, d) + sd, rtol=0, atol=1e-14 * scale_v)
        a_rb = np.cross(wdot, d) + np.cross(w, np.cross(w, d)) + sdd
        np.testing.assert_allclose(a, a_rb, rtol=0, atol=1e-8 * scale_a)


def test_to_tank_frame_inverts_place():
    X = points(500, 3)
    m = motion_3d()
    for t in TIMES:
        np.testing.assert_allclose(m.to_tank_frame(m.place(X, t)[0], t), X, rtol=0,
                                   atol=1e-14)
        nrm = m.rotate_vectors(X, t)
        np.testing.assert_allclose(nrm, (m.rotation(t) @ X.T).T, rtol=0, atol=1e-15)


@pytest.mark.parametrize("dim", [2, 3])
def test_split_invariance_bitwise(dim):
    if dim == 3:
        m = motion_3d()
    else:
        m = RigidMotion(2, (0.3, 0.2), {"y": [roll_table(), Harmonic(0.05, 1.3)]},
                        {"x": Harmonic(0.03, 1.1), "z": Harmonic(0.01, 0.9)})
    X = points(4099, dim)
    cuts = [0, 1, 8, 9, 1000, 1003, 2048, 4099]
    parts = [X[i:j] for i, j in zip(cuts[:-1], cuts[1:])]
    for t in (0.7, 2.3):
        whole = m.place(X, t)
        split = [m.place(np.ascontiguousarray(P), t) for P in parts]
        for k in range(3):
            assert_bits(whole[k], np.concatenate([s[k] for s in split]))
        x = whole[0]
        assert_bits(m.to_tank_frame(x, t),
                    np.concatenate([m.to_tank_frame(x[i:j], t)
                                    for i, j in zip(cuts[:-1], cuts[1:])]))
        assert_bits(m.rotate_vectors(X, t),
                    np.concatenate([m.rotate_vectors(P, t) for P in parts]))


# -------------------------------------------------------------------- swept bounds
def test_swept_bounds_contain_every_position():
    X = points(400, 3)
    m = motion_3d()
    lo, hi = m.swept_bounds(X)
    for t in np.linspace(0.0, 20.0, 401):
        x = m.place(X, t)[0]
        assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)
    # translation only: the bounding box grown by the amplitudes
    m = RigidMotion(3, (0.0, 0.0, 0.0), {}, {"y": Harmonic(-0.03, 1.0)})
    lo, hi = m.swept_bounds(X)
    np.testing.assert_array_equal(lo, X.min(axis=0) - [0.0, 0.03, 0.0])
    np.testing.assert_array_equal(hi, X.max(axis=0) + [0.0, 0.03, 0.0])
    for t in np.linspace(0.0, 2.0, 41):
        x = m.place(X, t)[0]
        assert np.all(x >= lo - 1e-15) and np.all(x <= hi + 1e-15)


def _build_grid_bounds(pos_ref, pivot, motion, sway_amp, heave_amp):
    """The (lo, hi) of parsph.case_setup.build_grid before its margin (2-D logic)."""
    if motion.is_moving:
        piv = np.asarray(pivot)
        lo, hi = pos_ref.min(axis=0), pos_ref.max(axis=0)
        if motion.roll_table is not None or motion.roll is not None:
            r = float(np.sqrt(((pos_ref - piv) ** 2).sum(axis=1)).max())
            lo, hi = piv - r, piv + r
        shift = np.array([abs(sway_amp), abs(heave_amp)])
        return lo - shift, hi + shift
    return pos_ref.min(axis=0), pos_ref.max(axis=0)


@pytest.mark.parametrize("roll,sway_amp,heave_amp", [
    (True, 0.03, -0.02), (True, 0.0, 0.0), (False, 0.05, 0.0), (False, 0.0, 0.0)])
def test_swept_bounds_2d_equal_build_grid(roll, sway_amp, heave_amp):
    from parsph.case_setup import build_grid
    from parsph.neighbors import CellGrid
    pivot = (0.45, 0.254)
    X = points(600, 2)
    rh = Harmonic(0.07, 1.5) if roll else None
    sway = Harmonic(sway_amp, 1.2) if sway_amp else None
    heave = Harmonic(heave_amp, 1.2) if heave_amp else None
    tm = TankMotion(pivot=pivot, roll=rh, sway=sway, heave=heave)
    rm = RigidMotion(2, pivot, {"y": [rh] if rh else []}, {"x": sway, "z": heave})
    lo, hi = rm.swept_bounds(X)
    lo_ref, hi_ref = _build_grid_bounds(X, pivot, tm, sway_amp, heave_amp)
    assert_bits(lo, lo_ref)
    assert_bits(hi, hi_ref)
    # and the real build_grid (a closed tank, so no head room is added)
    case = SimpleNamespace(
        motion=SimpleNamespace(pivot=pivot, sway=SimpleNamespace(amplitude=sway_amp),
                               heave=SimpleNamespace(amplitude=heave_amp)),
        limits=SimpleNamespace(domain_margin=0.01),
        tank=SimpleNamespace(shape="rectangular", closed_top=True))
    d = SimpleNamespace(cell_size=0.013)
    margin = 0.01 + 0.013
    assert build_grid(case, d, rm, X) == CellGrid.covering(lo - margin, hi + margin, 0.013)


# ------------------------------------------------------------------- validation
@pytest.mark.parametrize("kwargs,word", [
    (dict(dim=4, pivot=(0, 0, 0, 0)), "dim"),
    (dict(dim=3, pivot=(0.0, 0.0)), "pivot"),
    (dict(dim=2, pivot=(0.0, math.nan)), "pivot"),
    (dict(dim=2, pivot=(0, 0), rotations={"x": [Harmonic(0.1, 1.0)]}), "'x'"),
    (dict(dim=2, pivot=(0, 0), rotations={"z": [Harmonic(0.1, 1.0)]}), "'z'"),
    (dict(dim=3, pivot=(0, 0, 0), rotations={"w": [Harmonic(0.1, 1.0)]}), "'w'"),
    (dict(dim=3, pivot=(0, 0, 0), rotations={"x": [0.1]}), "RollTable or a Harmonic"),
    (dict(dim=3, pivot=(0, 0, 0), rotations={"y": 0.1}), "RollTable or a Harmonic"),
    (dict(dim=2, pivot=(0, 0), translations={"y": Harmonic(0.1, 1.0)}), "'y'"),
    (dict(dim=3, pivot=(0, 0, 0), translations={"q": Harmonic(0.1, 1.0)}), "'q'"),
    (dict(dim=3, pivot=(0, 0, 0), translations={"x": constant(1.0)}), "Harmonic"),
])
def test_validation(kwargs, word):
    with pytest.raises(ValueError, match=word.replace("(", r"\(")):
        RigidMotion(**kwargs)


def test_points_shape_validation():
    m = motion_3d()
    for bad in (np.zeros((4, 2)), np.zeros(3)):
        with pytest.raises(ValueError, match=r"X must be an \(n, 3\) array"):
            m.place(bad, 0.1)
        with pytest.raises(ValueError, match=r"X must be an \(n, 3\) array"):
            m.swept_bounds(bad)
    with pytest.raises(ValueError, match=r"x must be an \(n, 3\)"):
        m.to_tank_frame(np.zeros((2, 2)), 0.1)
    m2 = RigidMotion(2, (0.0, 0.0), {"y": Harmonic(0.1, 1.0)})
    with pytest.raises(ValueError, match=r"n must be an \(n, 2\)"):
        m2.rotate_vectors(np.zeros((2, 3)), 0.1)
