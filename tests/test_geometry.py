"""Tests for parsph.geometry (particle generation, hydrostatics, standing wave)."""

import math

import numpy as np
import pytest

from parsph import geometry as geo

# SPHERIC benchmark tank (tank frame, metres)
XL, XR, ZB, ZT = -0.45, 0.45, 0.0, 0.508
DP, NL = 0.004, 4


def min_pair_distance(pos):
    """Smallest distance between two distinct points (sorted sweep on x)."""
    p = pos[np.lexsort((pos[:, 1], pos[:, 0]))]
    best = np.inf
    # once every pair `shift` apart in x-order is further than `best` in x
    # alone, no later shift can beat it
    for shift in range(1, len(p)):
        d = np.hypot(p[shift:, 0] - p[:-shift, 0], p[shift:, 1] - p[:-shift, 1])
        best = min(best, d.min())
        if np.min(p[shift:, 0] - p[:-shift, 0]) > best:
            break
    return best


def dist_to_rect(pos, x0, x1, z0, z1):
    cx = np.clip(pos[:, 0], x0, x1)
    cz = np.clip(pos[:, 1], z0, z1)
    return np.hypot(pos[:, 0] - cx, pos[:, 1] - cz)


@pytest.fixture(scope="module")
def spheric_walls():
    return geo.rectangular_tank_walls(XL, XR, ZB, ZT, DP, NL, closed_top=True)


# ----------------------------------------------------------- rectangular walls
def test_spheric_wall_count(spheric_walls):
    pos, normal = spheric_walls
    n_x = 225                      # 0.9 / 0.004
    n_z = 127                      # 0.508 / 0.004
    expected = NL * n_x + NL * n_x + 2 * NL * n_z + 4 * NL * NL
    assert expected == 2880
    assert pos.shape == (expected, 2) and normal.shape == (expected, 2)
    assert pos.dtype == np.float64 and normal.dtype == np.float64


def test_spheric_walls_no_duplicates(spheric_walls):
    pos, _ = spheric_walls
    assert min_pair_distance(pos) >= DP * (1 - 1e-9)


def test_spheric_walls_distance_to_interior(spheric_walls):
    pos, _ = spheric_walls
    d = dist_to_rect(pos, XL, XR, ZB, ZT)
    assert d.min() >= DP / 2 - 1e-12
    assert d.max() <= NL * DP * math.sqrt(2) + 1e-12


def test_spheric_wall_normals(spheric_walls):
    pos, normal = spheric_walls
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-14)
    bottom = (pos[:, 1] < ZB) & (pos[:, 0] > XL) & (pos[:, 0] < XR)
    assert bottom.sum() == NL * 225
    np.testing.assert_allclose(normal[bottom], np.tile([0.0, 1.0], (bottom.sum(), 1)),
                               atol=1e-15)
    left = (pos[:, 0] < XL) & (pos[:, 1] > ZB) & (pos[:, 1] < ZT)
    np.testing.assert_allclose(normal[left], np.tile([1.0, 0.0], (left.sum(), 1)),
                               atol=1e-15)
    lid = (pos[:, 1] > ZT) & (pos[:, 0] > XL) & (pos[:, 0] < XR)
    np.testing.assert_allclose(normal[lid], np.tile([0.0, -1.0], (lid.sum(), 1)),
                               atol=1e-15)
    # normals point towards the interior: moving along them reduces the distance
    d0 = dist_to_rect(pos, XL, XR, ZB, ZT)
    d1 = dist_to_rect(pos + 1e-4 * normal, XL, XR, ZB, ZT)
    assert np.all(d1 < d0)
    # corner particle at equal offsets has the exact diagonal normal
    i = np.argmin(np.hypot(pos[:, 0] - (XL - DP / 2), pos[:, 1] - (ZB - DP / 2)))
    np.testing.assert_allclose(normal[i], [math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)


def test_spheric_wall_lattice(spheric_walls):
    pos, _ = spheric_walls
    # first bottom particle half a spacing from the corner, first layer half below
    assert np.isclose(pos[:, 1].max(), ZT + (NL - 0.5) * DP)
    assert np.isclose(pos[:, 0].min(), XL - (NL - 0.5) * DP)
    bottom0 = pos[np.isclose(pos[:, 1], ZB - DP / 2)]
    assert bottom0.shape[0] == 225 + 2 * NL
    np.testing.assert_allclose(np.sort(bottom0[:, 0])[NL], XL + DP / 2, atol=1e-15)


def test_open_top_walls():
    pos, normal = geo.rectangular_tank_walls(XL, XR, ZB, ZT, DP, NL, closed_top=False)
    assert pos.shape[0] == NL * 225 + 2 * NL * 127 + 2 * NL * NL
    assert pos[:, 1].max() < ZT
    assert min_pair_distance(pos) >= DP * (1 - 1e-9)
    d = dist_to_rect(pos, XL, XR, ZB, ZT)
    assert d.min() >= DP / 2 - 1e-12


def test_walls_deterministic(spheric_walls):
    pos, normal = geo.rectangular_tank_walls(XL, XR, ZB, ZT, DP, NL)
    np.testing.assert_array_equal(pos, spheric_walls[0])
    np.testing.assert_array_equal(normal, spheric_walls[1])


@pytest.mark.parametrize("kwargs, word", [
    (dict(dp=-1.0), "dp"),
    (dict(dp=0.0), "dp"),
    (dict(layers=0), "layers"),
    (dict(layers=2.5), "layers"),
    (dict(x_right=-0.5), "x_right"),
    (dict(z_top=-1.0), "z_top"),
])
def test_walls_bad_parameters(kwargs, word):
    args = dict(x_left=XL, x_right=XR, z_bottom=ZB, z_top=ZT, dp=DP, layers=NL)
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        geo.rectangular_tank_walls(**args)


# ---------------------------------------------------------------- circular walls
def test_circular_walls():
    R, dp, nl, cx, cz = 0.3, 0.005, 3, 0.1, -0.2
    pos, normal = geo.circular_tank_walls(cx, cz, R, dp, nl)
    r = np.hypot(pos[:, 0] - cx, pos[:, 1] - cz)
    radii = R + (np.arange(nl) + 0.5) * dp
    counts = [max(3, round(2 * math.pi * rk / dp)) for rk in radii]
    assert pos.shape == (sum(counts), 2)
    start = 0
    for rk, nk in zip(radii, counts):
        ring = slice(start, start + nk)
        np.testing.assert_allclose(r[ring], rk, rtol=0, atol=1e-14)
        spacing = 2 * math.pi * rk / nk
        assert abs(spacing / dp - 1) < 0.01
        start += nk
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-14)
    toward = np.column_stack([cx - pos[:, 0], cz - pos[:, 1]]) / r[:, None]
    np.testing.assert_allclose(normal, toward, atol=1e-12)
    assert min_pair_distance(pos) > 0.5 * dp


def test_circular_walls_bad():
    with pytest.raises(ValueError, match="radius"):
        geo.circular_tank_walls(0, 0, -1.0, 0.01, 2)
    with pytest.raises(ValueError, match="dp"):
        geo.circular_tank_walls(0, 0, 1.0, 0.0, 2)


# ----------------------------------------------------------------------- fluid
def test_fill_rectangle_spheric():
    pos = geo.fill_rectangle(XL, XR, 0.0, 0.093, DP)
    assert pos.shape == (225 * 23, 2) == (5175, 2)
    assert pos[:, 0].min() == pytest.approx(XL + DP / 2, abs=1e-15)
    assert pos[:, 0].max() == pytest.approx(XR - DP / 2, abs=1e-12)
    assert pos[:, 1].max() == pytest.approx(22.5 * DP, abs=1e-15)
    assert min_pair_distance(pos) >= DP * (1 - 1e-9)


def test_fill_rectangle_no_overlap_with_walls(spheric_walls):
    fluid = geo.fill_rectangle(XL, XR, ZB, ZT, DP)
    allp = np.vstack([fluid, spheric_walls[0]])
    assert min_pair_distance(allp) >= DP * (1 - 1e-9)


def test_fill_rectangle_bad():
    with pytest.raises(ValueError, match="dp"):
        geo.fill_rectangle(0, 1, 0, 1, -1)
    with pytest.raises(ValueError, match="x1"):
        geo.fill_rectangle(1, 0, 0, 1, 0.1)


def test_fill_circle_half_full():
    R, dp, cx, cz = 0.5, 0.005, 0.2, 0.7
    pos = geo.fill_circle(cx, cz, R, dp, z_fill=cz)
    r = np.hypot(pos[:, 0] - cx, pos[:, 1] - cz)
    assert r.max() <= R - dp / 2 + 1e-12
    assert pos[:, 1].max() < cz
    # each particle is a dp x dp cell; centres fill a half disc of radius
    # R - dp/2, so (Gauss circle) the count is about its area / dp^2
    estimate = math.pi * (R - dp / 2) ** 2 / 2 / dp ** 2
    assert abs(pos.shape[0] / estimate - 1) < 0.02
    # the naive full-radius estimate is also within 2 % at R / dp = 100
    assert abs(pos.shape[0] / (math.pi * R ** 2 / 2 / dp ** 2) - 1) < 0.02
    # symmetric about the vertical axis
    np.testing.assert_allclose(np.sort(pos[:, 0] - cx), np.sort(cx - pos[:, 0]), atol=1e-12)
    assert min_pair_distance(pos) >= dp * (1 - 1e-9)


def test_fill_circle_full_and_empty():
    R, dp = 0.1, 0.004
    full = geo.fill_circle(0, 0, R, dp, z_fill=10.0)
    half = geo.fill_circle(0, 0, R, dp, z_fill=0.0)
    assert full.shape[0] > half.shape[0] > 0
    assert geo.fill_circle(0, 0, R, dp, z_fill=-R).shape == (0, 2)


# ------------------------------------------------------------------ hydrostatics
def test_hydrostatic_density_round_trip():
    rho0, g, gamma = 1000.0, 9.81, 7.0
    c0 = 20.0
    B = rho0 * c0 ** 2 / gamma
    z_s = 0.093
    z = np.linspace(0.0, 0.093, 50)
    rho = geo.hydrostatic_density(z, z_s, rho0, g, B, gamma)
    p = B * ((rho / rho0) ** gamma - 1.0)
    expected = rho0 * g * (z_s - z)
    np.testing.assert_allclose(p, expected, rtol=1e-9, atol=1e-9 * expected.max())
    assert rho[0] > rho[-1] == pytest.approx(rho0)


def test_hydrostatic_density_bad():
    with pytest.raises(ValueError, match="g"):
        geo.hydrostatic_density(0.0, 1.0, 1000.0, -9.81, 1e5, 7.0)
    with pytest.raises(ValueError, match="gamma"):
        geo.hydrostatic_density(0.0, 1.0, 1000.0, 9.81, 1e5, 0.0)


# ----------------------------------------------------------------- standing wave
L, H, EPS, G = 2.0, 1.0, 0.1, 1.0


def test_standing_wave_omega():
    k = math.pi
    assert geo.standing_wave_omega(L, H, G) == pytest.approx(math.sqrt(G * k * math.tanh(k * H)))


def test_standing_wave_divergence_free():
    k = math.pi
    om = geo.standing_wave_omega(L, H, G)
    K = EPS * G * H * k / (2 * om * math.cosh(k * H))
    h = 1e-5
    pts = np.array([[0.3, 0.2], [1.1, 0.7], [1.7, 0.95], [0.05, 0.5]])
    ex, ez = np.array([h, 0.0]), np.array([0.0, h])
    dudx = (geo.standing_wave_velocity(pts + ex, L, H, EPS, G)[:, 0]
            - geo.standing_wave_velocity(pts - ex, L, H, EPS, G)[:, 0]) / (2 * h)
    dvdz = (geo.standing_wave_velocity(pts + ez, L, H, EPS, G)[:, 1]
            - geo.standing_wave_velocity(pts - ez, L, H, EPS, G)[:, 1]) / (2 * h)
    assert np.all(np.abs(dudx + dvdz) < 1e-6 * K * k)
    # and the field is not trivially zero
    assert np.abs(dudx).max() > 0.1 * K * k


def test_standing_wave_boundaries():
    z = np.linspace(0, H, 11)
    for x in (0.0, L):
        pts = np.column_stack([np.full_like(z, x), z])
        u = geo.standing_wave_velocity(pts, L, H, EPS, G)[:, 0]
        assert np.abs(u).max() < 1e-15
    # no normal flow through the bottom
    pts = np.column_stack([np.linspace(0, L, 7), np.zeros(7)])
    assert np.abs(geo.standing_wave_velocity(pts, L, H, EPS, G)[:, 1]).max() < 1e-15


def test_standing_wave_values():
    k = math.pi
    om = geo.standing_wave_omega(L, H, G)
    K = EPS * G * H * k / (2 * om * math.cosh(k * H))
    vel = geo.standing_wave_velocity(np.array([[0.5, H], [0.0, H]]), L, H, EPS, G)
    np.testing.assert_allclose(vel[0], [K * math.cosh(k * H), 0.0], atol=1e-15)
    np.testing.assert_allclose(vel[1], [0.0, -K * math.sinh(k * H)], atol=1e-15)
