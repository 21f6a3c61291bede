"""Tests for parsph.geometry3d (3-D tank walls, obstacles, fluid, box standing modes)."""

import math

import numpy as np
import pytest

from parsph import geometry as geo
from parsph import geometry3d as g3

DP = 0.01
TOL = 1e-9 * DP

# the 33 integer offsets v with |v| <= 2 (shells |v|^2 = 0, 1, 2, 3, 4)
N_WITHIN_2 = 1 + 6 + 12 + 8 + 6


def keys(pos, origin, dp):
    """Integer lattice indices i of pos = origin + (i + 1/2) dp (asserting alignment)."""
    f = (np.asarray(pos) - origin) / dp - 0.5
    k = np.rint(f)
    assert np.abs(f - k).max() < 1e-6
    return k.astype(np.int64)


def keyset(k):
    return {tuple(r) for r in k}


def nearest_dist(queries, pts, chunk=400):
    """Distance from each query point to its nearest point of pts (brute force)."""
    out = np.empty(len(queries))
    for s in range(0, len(queries), chunk):
        q = queries[s:s + chunk]
        d2 = ((q[:, None, :] - pts[None, :, :]) ** 2).sum(axis=2)
        out[s:s + chunk] = np.sqrt(d2.min(axis=1))
    return out


def min_pair_distance(pts, chunk=400):
    best = np.inf
    for s in range(0, len(pts), chunk):
        q = pts[s:s + chunk]
        d2 = ((q[:, None, :] - pts[None, :, :]) ** 2).sum(axis=2)
        idx = np.arange(s, s + len(q))
        d2[np.arange(len(q)), idx] = np.inf
        best = min(best, math.sqrt(d2.min()))
    return best


def clamp_box(pos, lo, hi):
    return np.clip(pos, lo, hi)


def clamp_cylinder(pos, cx, cz, R, y0, y1):
    r = np.hypot(pos[:, 0] - cx, pos[:, 2] - cz)
    s = np.minimum(1.0, R / np.maximum(r, 1e-300))
    return np.column_stack([cx + (pos[:, 0] - cx) * s, np.clip(pos[:, 1], y0, y1),
                            cz + (pos[:, 2] - cz) * s])


# ------------------------------------------------------------------- box walls
def test_box_walls_count_closed_formula():
    lo, hi, dp, nl = (-0.45, 0.0, 0.0), (0.45, 0.064, 0.508), 0.004, 4
    nx, ny, nz = 225, 16, 127
    pos, normal = g3.box_tank_walls(lo, hi, dp, nl)
    expected = (nx + 2 * nl) * (ny + 2 * nl) * (nz + 2 * nl) - nx * ny * nz
    assert expected == 297720
    assert pos.shape == normal.shape == (expected, 3)
    assert pos.dtype == normal.dtype == np.float64
    assert pos.flags.c_contiguous and normal.flags.c_contiguous
    open_pos, _ = g3.box_tank_walls(lo, hi, dp, nl, closed_top=False)
    assert open_pos.shape[0] == (nx + 2 * nl) * (ny + 2 * nl) * (nz + nl) - nx * ny * nz
    assert open_pos[:, 2].max() < hi[2]


@pytest.mark.parametrize("closed_top", [True, False])
def test_box_walls_every_shell_point_present(closed_top):
    lo, hi, nl = np.array([0.1, -0.2, 0.0]), np.array([0.17, -0.15, 0.04]), 3
    pos, _ = g3.box_tank_walls(lo, hi, DP, nl, closed_top=closed_top)
    # independent construction: all cell centres of the expanded box, minus
    # those inside the interior box (and above the top if open)
    ax = [lo[d] - nl * DP + (np.arange(round((hi[d] - lo[d]) / DP) + 2 * nl) + 0.5) * DP
          for d in range(3)]
    X, Y, Z = np.meshgrid(*ax, indexing="ij")
    full = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    inside = np.all((full > lo) & (full < hi), axis=1)
    keep = ~inside if closed_top else ~inside & (full[:, 2] < hi[2])
    want = keyset(keys(full[keep], lo, DP))
    got = keys(pos, lo, DP)
    assert len(keyset(got)) == len(got)            # no duplicates
    assert keyset(got) == want
    assert (pos[:, 2] <= hi[2]).all() or closed_top


def test_box_walls_normals():
    lo, hi, nl = np.array([0.0, 0.0, 0.0]), np.array([0.08, 0.05, 0.06]), 3
    pos, normal = g3.box_tank_walls(lo, hi, DP, nl)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-14)
    d = clamp_box(pos, lo, hi) - pos
    dist = np.linalg.norm(d, axis=1)
    assert dist.min() >= DP / 2 - 1e-12
    assert dist.max() <= math.sqrt(3) * nl * DP + 1e-12
    assert np.all(np.einsum("ij,ij->i", normal, d) > 0)
    np.testing.assert_allclose(normal, d / dist[:, None], atol=1e-14)
    # face particles: exact face normals; corner particle: exact diagonal
    bottom = (pos[:, 2] < 0) & np.all((pos[:, :2] > lo[:2]) & (pos[:, :2] < hi[:2]), axis=1)
    assert bottom.sum() == nl * 8 * 5
    np.testing.assert_allclose(normal[bottom], np.tile([0, 0, 1.0], (bottom.sum(), 1)),
                               atol=1e-15)
    east = (pos[:, 0] > hi[0]) & np.all((pos[:, 1:] > lo[1:]) & (pos[:, 1:] < hi[1:]), axis=1)
    np.testing.assert_allclose(normal[east], np.tile([-1.0, 0, 0], (east.sum(), 1)),
                               atol=1e-15)
    i = np.argmin(np.linalg.norm(pos - (hi + DP / 2), axis=1))
    np.testing.assert_allclose(normal[i], -np.ones(3) / math.sqrt(3), atol=1e-12)


def test_box_fluid_points_have_full_neighbourhood():
    lo, hi, nl = np.array([0.0, 0.0, 0.0]), np.array([0.06, 0.05, 0.04]), 2
    walls, _ = g3.box_tank_walls(lo, hi, DP, nl)
    fluid = g3.fill_box(lo, hi, DP)
    assert fluid.shape == (6 * 5 * 4, 3)
    allp = np.vstack([fluid, walls])
    assert min_pair_distance(allp) >= DP * (1 - 1e-9)
    d = np.linalg.norm(fluid[:, None, :] - allp[None, :, :], axis=2)
    counts = (d <= 2 * DP * (1 + 1e-9)).sum(axis=1)
    np.testing.assert_array_equal(counts, N_WITHIN_2)


@pytest.mark.parametrize("hi, word", [
    ((0.08, 0.05, 0.0605), "height"),
    ((0.0805, 0.05, 0.06), "length"),
    ((0.08, 0.055, 0.06), "breadth"),
])
def test_box_walls_non_whole_dimension(hi, word):
    with pytest.raises(ValueError, match=word) as exc:
        g3.box_tank_walls((0, 0, 0), hi, DP, 2)
    assert "dp" in str(exc.value)


def test_box_walls_round_off_tolerated():
    # 0.9 / 0.004 and 0.508 / 0.004 are not exact in floating point
    pos, _ = g3.box_tank_walls((-0.45, 0, 0), (0.45, 0.012, 0.508), 0.004, 1)
    assert pos.shape[0] == 227 * 5 * 129 - 225 * 3 * 127


@pytest.mark.parametrize("kwargs, word", [
    (dict(dp=0.0), "dp"), (dict(dp=-1.0), "dp"), (dict(layers=0), "layers"),
    (dict(layers=1.5), "layers"), (dict(hi=(0.1, 0.1)), "hi"),
    (dict(hi=(0.1, -0.1, 0.1)), r"hi\[1\]"), (dict(lo=(0, np.nan, 0)), r"lo\[1\]"),
])
def test_box_walls_bad_parameters(kwargs, word):
    args = dict(lo=(0, 0, 0), hi=(0.1, 0.1, 0.1), dp=DP, layers=2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        g3.box_tank_walls(**args)


# -------------------------------------------------------------- cylinder walls
CYL = dict(centre_x=0.3, centre_z=0.2, radius=0.1, y0=-0.05, y1=0.07)


@pytest.fixture(scope="module")
def cylinder():
    nl = 3
    pos, normal = g3.cylinder_tank_walls(dp=DP, layers=nl, **CYL)
    return pos, normal, nl


def test_cylinder_side_wall(cylinder):
    pos, normal, nl = cylinder
    cx, cz, R, y0, y1 = CYL["centre_x"], CYL["centre_z"], CYL["radius"], CYL["y0"], CYL["y1"]
    side = (pos[:, 1] > y0) & (pos[:, 1] < y1)
    ring_pos, ring_nrm = geo.circular_tank_walls(cx, cz, R, DP, nl)
    assert side.sum() == 12 * len(ring_pos)
    r = np.hypot(pos[side, 0] - cx, pos[side, 2] - cz)
    radii = R + (np.arange(nl) + 0.5) * DP
    assert np.abs(r[:, None] - radii[None, :]).min(axis=1).max() < 1e-12
    ys = np.unique(np.round(pos[side, 1], 12))
    np.testing.assert_allclose(ys, y0 + (np.arange(12) + 0.5) * DP, atol=1e-12)
    # each slice is the 2-D ring set with its normals (y component zero)
    sl = side & np.isclose(pos[:, 1], y0 + 3.5 * DP)
    np.testing.assert_allclose(pos[sl][:, [0, 2]], ring_pos, atol=1e-15)
    np.testing.assert_allclose(normal[sl][:, [0, 2]], ring_nrm, atol=1e-15)
    assert np.all(normal[side, 1] == 0.0)


def test_cylinder_end_plates_cover_disc(cylinder):
    pos, normal, nl = cylinder
    cx, cz, R, y0, y1 = CYL["centre_x"], CYL["centre_z"], CYL["radius"], CYL["y0"], CYL["y1"]
    r_out = R + nl * DP
    h = (np.arange(-20, 20) + 0.5) * DP              # symmetric offsets, beyond r_out
    OX, OZ = np.meshgrid(h, h, indexing="ij")
    disc = np.hypot(OX, OZ).ravel() <= r_out + 1e-12
    want = keyset(np.rint(np.column_stack([OX.ravel(), OZ.ravel()])[disc] / DP - 0.5)
                  .astype(np.int64))
    for yp in np.concatenate([y0 - (np.arange(nl) + 0.5) * DP, y1 + (np.arange(nl) + 0.5) * DP]):
        plate = pos[np.isclose(pos[:, 1], yp)]
        got = keys(plate[:, [0, 2]], (cx, cz), DP)
        assert len(keyset(got)) == len(got)
        assert keyset(got) == want
    n_plate = int(disc.sum())
    assert pos.shape[0] == 12 * len(geo.circular_tank_walls(cx, cz, R, DP, nl)[0]) \
        + 2 * nl * n_plate


def test_cylinder_normals(cylinder):
    pos, normal, _ = cylinder
    cx, cz, R, y0, y1 = CYL["centre_x"], CYL["centre_z"], CYL["radius"], CYL["y0"], CYL["y1"]
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-14)
    d = clamp_cylinder(pos, cx, cz, R, y0, y1) - pos
    assert np.linalg.norm(d, axis=1).min() >= DP / 2 - 1e-12
    assert np.all(np.einsum("ij,ij->i", normal, d) > 0)
    r = np.hypot(pos[:, 0] - cx, pos[:, 2] - cz)
    low = (pos[:, 1] < y0) & (r <= R)
    high = (pos[:, 1] > y1) & (r <= R)
    assert low.sum() > 0 and high.sum() == low.sum()
    np.testing.assert_allclose(normal[low], np.tile([0, 1.0, 0], (low.sum(), 1)), atol=1e-15)
    np.testing.assert_allclose(normal[high], np.tile([0, -1.0, 0], (high.sum(), 1)), atol=1e-15)
    beyond = (pos[:, 1] < y0) & (r > R)
    np.testing.assert_allclose(normal[beyond],
                               d[beyond] / np.linalg.norm(d[beyond], axis=1)[:, None],
                               atol=1e-14)


def test_cylinder_shell_has_no_holes(cylinder):
    pos, _, nl = cylinder
    cx, cz, R, y0, y1 = CYL["centre_x"], CYL["centre_z"], CYL["radius"], CYL["y0"], CYL["y1"]
    assert min_pair_distance(pos) > 0.5 * DP
    # random points of the solid shell, up to (layers - 1/2) dp from the liquid,
    # including the rim where side and end walls meet: a particle within ~0.87 dp
    rng = np.random.default_rng(1)
    q = np.column_stack([rng.uniform(cx - R - nl * DP, cx + R + nl * DP, 60000),
                         rng.uniform(y0 - nl * DP, y1 + nl * DP, 60000),
                         rng.uniform(cz - R - nl * DP, cz + R + nl * DP, 60000)])
    dl = np.linalg.norm(clamp_cylinder(q, cx, cz, R, y0, y1) - q, axis=1)
    q = q[(dl > 0) & (dl <= (nl - 0.5) * DP)][:4000]
    assert len(q) > 2000
    rim = q[(q[:, 1] < y0) & (np.hypot(q[:, 0] - cx, q[:, 2] - cz) > R)]
    assert len(rim) > 50
    assert nearest_dist(q, pos).max() < 0.9 * DP


def test_cylinder_bad_length():
    with pytest.raises(ValueError, match="y1 - y0"):
        g3.cylinder_tank_walls(0, 0, 0.1, 0.0, 0.105, DP, 2)
    with pytest.raises(ValueError, match="y1"):
        g3.cylinder_tank_walls(0, 0, 0.1, 0.1, 0.0, DP, 2)
    with pytest.raises(ValueError, match="radius"):
        g3.cylinder_tank_walls(0, 0, -0.1, 0.0, 0.1, DP, 2)


# -------------------------------------------------------------------- obstacle
def expected_obstacle_normals(pos, lo, hi, resting):
    """Brute force: sum of outward normals of the nearest liquid faces."""
    dist, out = [], []
    for d in range(3):
        for sign in (-1, 1):
            if d == 2 and sign < 0 and resting:
                continue
            dist.append(pos[:, d] - lo[d] if sign < 0 else hi[d] - pos[:, d])
            e = np.zeros(3)
            e[d] = sign
            out.append(e)
    dist = np.array(dist)
    near = np.abs(dist - dist.min(axis=0)) <= 1e-9 * DP
    s = near.T.astype(float) @ np.array(out)
    return s / np.linalg.norm(s, axis=1)[:, None], dist.min(axis=0)


@pytest.mark.parametrize("floor, expected", [(None, 10 * 8 * 8 - 6 * 4 * 4),
                                             (0.0, 10 * 8 * 8 - 6 * 4 * 6)])
def test_obstacle_hollow_shell(floor, expected):
    lo, hi, nl = np.array([0.1, 0.02, 0.0]), np.array([0.2, 0.1, 0.08]), 2
    pos, normal, rlo, rhi = g3.obstacle_box_walls(lo, hi, DP, nl, floor_z=floor)
    np.testing.assert_array_equal(rlo, lo)
    np.testing.assert_allclose(rhi, hi, atol=1e-15)
    assert pos.shape == normal.shape == (expected, 3)
    assert pos.dtype == normal.dtype == np.float64
    # exactly the lattice points within `layers` dp of a liquid face
    resting = floor is not None
    ax = [lo[d] + (np.arange(round((hi[d] - lo[d]) / DP)) + 0.5) * DP for d in range(3)]
    X, Y, Z = np.meshgrid(*ax, indexing="ij")
    full = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    _, dmin = expected_obstacle_normals(full, lo, hi, resting)
    want = keyset(keys(full[dmin < nl * DP], lo, DP))
    assert keyset(keys(pos, lo, DP)) == want
    # normals: unit, outwards, as the brute-force rule
    exp, dist = expected_obstacle_normals(pos, lo, hi, resting)
    assert dist.max() < nl * DP and dist.min() == pytest.approx(DP / 2)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(normal, exp, atol=1e-12)
    moved = pos + 2 * nl * DP * normal              # walk out along the normal
    assert not np.any(np.all((moved > lo) & (moved < hi), axis=1))
    corner = np.argmin(np.linalg.norm(pos - (hi - DP / 2), axis=1))
    np.testing.assert_allclose(normal[corner], np.ones(3) / math.sqrt(3), atol=1e-12)
    if resting:
        # bottom face rests on the floor: no downward normal, hollow open at the floor
        assert normal[:, 2].min() >= 0.0
        inner = (pos[:, 2] < DP) & np.all((pos[:, :2] > lo[:2] + nl * DP)
                                           & (pos[:, :2] < hi[:2] - nl * DP), axis=1)
        assert not inner.any()
    else:
        assert normal[:, 2].min() == -1.0


def test_obstacle_non_multiple_rounded_and_reported():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([0.095, 0.043, 0.062])
    pos, normal, rlo, rhi = g3.obstacle_box_walls(lo, hi, DP, 1)
    n = np.array([10, 4, 6])                        # 9.5 -> 10, 4.3 -> 4, 6.2 -> 6
    np.testing.assert_allclose(rhi - rlo, n * DP, atol=1e-15)
    np.testing.assert_allclose(0.5 * (rlo + rhi), 0.5 * (lo + hi), atol=1e-15)
    k = keys(pos, rlo, DP)
    assert k.min() == 0 and np.array_equal(k.max(axis=0), n - 1)
    assert pos.shape[0] == 10 * 4 * 6 - 8 * 2 * 4
    # resting on the floor: the bottom stays on it, only the top moves
    pos, normal, rlo, rhi = g3.obstacle_box_walls(lo, hi, DP, 1, floor_z=0.0)
    assert rlo[2] == 0.0 and rhi[2] == pytest.approx(0.06)
    assert pos[:, 2].min() == pytest.approx(DP / 2)
    # tiny dimension: at least one particle
    _, _, rlo, rhi = g3.obstacle_box_walls(lo, (0.003, 0.05, 0.05), DP, 1)
    assert rhi[0] - rlo[0] == pytest.approx(DP)


def test_obstacle_thin_plate_normals():
    pos, normal, _, _ = g3.obstacle_box_walls((0, 0, 0), (0.01, 0.05, 0.05), DP, 2)
    assert pos.shape[0] == 25
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-14)
    mid = np.argmin(np.linalg.norm(pos - [0.005, 0.025, 0.025], axis=1))
    np.testing.assert_allclose(normal[mid], [-1.0, 0, 0])


def test_obstacle_bad_floor():
    with pytest.raises(ValueError, match="floor_z"):
        g3.obstacle_box_walls((0, 0, 0), (0.1, 0.1, 0.1), DP, 1, floor_z=0.01)


# ----------------------------------------------------------------------- fluid
def test_fill_box_count_and_order():
    lo, hi, dp = (-0.45, 0.0, 0.0), (0.45, 0.064, 0.093), 0.004
    pos = g3.fill_box(lo, hi, dp)
    assert pos.shape == (225 * 16 * 23, 3)
    assert pos.dtype == np.float64 and pos.flags.c_contiguous
    np.testing.assert_allclose(pos.min(axis=0), np.array(lo) + dp / 2, atol=1e-12)
    np.testing.assert_allclose(pos.max(axis=0), [0.45 - dp / 2, 0.064 - dp / 2, 22.5 * dp],
                               atol=1e-12)
    k = keys(pos, np.array(lo), dp)
    flat = (k[:, 2] * 16 + k[:, 1]) * 225 + k[:, 0]     # z slowest, x fastest
    np.testing.assert_array_equal(flat, np.arange(len(pos)))


def test_fill_cylinder():
    cx, cz, R, y0, y1, z_fill = 0.3, 0.2, 0.1, -0.05, 0.07, 0.22
    pos = g3.fill_cylinder(cx, cz, R, y0, y1, DP, z_fill)
    disc = geo.fill_circle(cx, cz, R, DP, z_fill)
    assert pos.shape == (12 * len(disc), 3)
    np.testing.assert_allclose(pos[:len(disc)][:, [0, 2]], disc)
    assert np.all(pos[:len(disc), 1] == y0 + DP / 2)
    assert np.hypot(pos[:, 0] - cx, pos[:, 2] - cz).max() <= R - DP / 2 + 1e-12
    assert pos[:, 2].max() < z_fill
    assert pos[:, 1].min() > y0 and pos[:, 1].max() < y1
    walls, _ = g3.cylinder_tank_walls(cx, cz, R, y0, y1, DP, 2)
    assert nearest_dist(pos, walls).min() >= DP * (1 - 1e-9)


# --------------------------------------------------------------- remove_inside
def test_remove_inside_aligned_obstacle():
    tank_hi = np.array([0.3, 0.2, 0.15])
    fluid = g3.fill_box((0, 0, 0), tank_hi, DP)
    obs, onrm, rlo, rhi = g3.obstacle_box_walls((0.1, 0.05, 0.0), (0.2, 0.12, 0.08), DP, 2,
                                                floor_z=0.0)
    kept = g3.remove_inside(fluid, rlo, rhi, DP / 2 - TOL)
    assert kept.shape == (30 * 20 * 15 - 10 * 7 * 8, 3)
    assert not np.any(np.all((kept > rlo - DP / 2 + TOL) & (kept < rhi + DP / 2 - TOL), axis=1))
    assert nearest_dist(kept, obs).min() >= DP * (1 - 1e-9)
    # no gap: one spacing out from every face particle of the outer layer there is fluid
    axis = np.isclose(np.abs(onrm).max(axis=1), 1.0)
    _, dmin = expected_obstacle_normals(obs, rlo, rhi, True)
    face = axis & np.isclose(dmin, DP / 2)
    fk = keyset(keys(kept, np.zeros(3), DP))
    probe = obs[face] + DP * onrm[face]
    assert len(probe) > 100
    assert keyset(keys(probe, np.zeros(3), DP)) <= fk


def test_remove_inside_misaligned_obstacle_gap_below_one_spacing():
    fluid = g3.fill_box((0, 0, 0), (0.3, 0.2, 0.15), DP)
    _, _, rlo, rhi = g3.obstacle_box_walls((0.103, 0.052, 0.0), (0.197, 0.118, 0.083), DP, 1,
                                           floor_z=0.0)
    kept = g3.remove_inside(fluid, rlo, rhi, DP / 2 - TOL)
    # no kept cell overlaps the obstacle
    assert not np.any(np.all((kept > rlo - DP / 2 + TOL) & (kept < rhi + DP / 2 - TOL), axis=1))
    # beside each liquid face, along every lattice line crossing it, the nearest
    # fluid centre is between dp/2 and 3 dp/2 from the face (gap < one spacing)
    for d in range(3):
        others = [e for e in range(3) if e != d]
        over = np.all((kept[:, others] > rlo[others]) & (kept[:, others] < rhi[others]), axis=1)
        lines = np.unique(np.round(kept[over][:, others] / DP, 6), axis=0)
        for sign, face in ((1, rhi[d]), (-1, rlo[d])):
            if d == 2 and sign < 0:
                continue                                  # rests on the floor
            gap = sign * (kept[over, d] - face)
            lid = np.round(kept[over][:, others] / DP, 6)
            for line in lines:
                g_line = gap[np.all(lid == line, axis=1) & (gap > 0)]
                assert DP / 2 - TOL <= g_line.min() < 1.5 * DP


def test_remove_inside_rule_and_errors():
    pts = np.array([[0.5, 0.5, 0.5], [1.0 + 0.005, 0.5, 0.5], [1.0 + 0.004, 0.5, 0.5]])
    kept = g3.remove_inside(pts, (0, 0, 0), (1, 1, 1), 0.005 - TOL)
    np.testing.assert_array_equal(kept, pts[1:2])
    with pytest.raises(ValueError, match="margin"):
        g3.remove_inside(pts, (0, 0, 0), (1, 1, 1), -0.1)
    with pytest.raises(ValueError, match="points"):
        g3.remove_inside(pts[:, :2], (0, 0, 0), (1, 1, 1), 0.0)


# ------------------------------------------------------------------- rounding
def test_whole_count():
    # the nearest whole number of spacings, an exact half to the even count, at least one
    assert g3.whole_count(0.062, 0.004) == 16          # 15.5 -> 16
    assert g3.whole_count(0.9, 0.004) == 225
    assert g3.whole_count(0.9, 0.008) == 112           # 112.5 -> 112
    assert g3.whole_count(3.22, 0.04) == 80            # 80.5 -> 80
    assert g3.whole_count(0.0601, 0.004) == 15
    assert g3.whole_count(0.001, 0.004) == 1


# ------------------------------------------------------------- box modes
L, B, H, EPS, G = 1.0, 0.5, 0.3, 0.1, 9.81


def sample(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([0, 0, 0], [L, B, H], (n, 3))


def test_box_mode_omega_11():
    k = math.pi * math.sqrt(1 / L ** 2 + 1 / B ** 2)
    assert g3.box_mode_omega(L, B, H, G, 1, 1) == pytest.approx(
        math.sqrt(G * k * math.tanh(k * H)), rel=1e-14)
    assert g3.box_mode_omega(2.0, B, 1.0, G, 2, 0) == pytest.approx(
        geo.standing_wave_omega(2.0, 1.0, G), rel=1e-14)


@pytest.mark.parametrize("m, n", [(1, 0), (1, 1), (2, 3), (0, 2)])
def test_box_mode_divergence_free_and_potential(m, n):
    p = sample(200)
    h = 1e-5
    div = np.zeros(len(p))
    scale = np.zeros(len(p))
    kx, ky = m * math.pi / L, n * math.pi / B
    k = math.hypot(kx, ky)
    omega = g3.box_mode_omega(L, B, H, G, m, n)
    K = EPS * G * H * k / (2 * omega * math.cosh(k * H))
    def phi(q):
        return -(K / k) * np.cos(kx * q[:, 0]) * np.cos(ky * q[:, 1]) * np.cosh(k * q[:, 2])
    u = g3.box_mode_velocity(p, L, B, H, EPS, G, m, n)
    for d in range(3):
        e = np.zeros(3)
        e[d] = h
        up = g3.box_mode_velocity(p + e, L, B, H, EPS, G, m, n)[:, d]
        um = g3.box_mode_velocity(p - e, L, B, H, EPS, G, m, n)[:, d]
        div += (up - um) / (2 * h)
        scale += np.abs(up - um) / (2 * h)
        grad = (phi(p + e) - phi(p - e)) / (2 * h)
        np.testing.assert_allclose(u[:, d], grad, rtol=0, atol=1e-6 * np.abs(u).max())
    assert np.abs(div).max() <= 1e-6 * scale.max()


@pytest.mark.parametrize("m, n", [(1, 1), (3, 2)])
def test_box_mode_no_normal_flow_through_walls(m, n):
    p = sample(300, seed=2)
    scale = np.abs(g3.box_mode_velocity(p, L, B, H, EPS, G, m, n)).max()
    for d, value in ((0, 0.0), (0, L), (1, 0.0), (1, B), (2, 0.0)):
        q = p.copy()
        q[:, d] = value
        v = g3.box_mode_velocity(q, L, B, H, EPS, G, m, n)
        assert np.abs(v[:, d]).max() <= 1e-12 * scale


def test_box_mode_20_matches_2d():
    rng = np.random.default_rng(3)
    Lw, Hw = 2.0, 1.0
    p = rng.uniform([0, -3, 0], [Lw, 3, Hw], (500, 3))       # any y
    v3 = g3.box_mode_velocity(p, Lw, 0.7, Hw, EPS, G, 2, 0)
    v2 = geo.standing_wave_velocity(p[:, [0, 2]], Lw, Hw, EPS, G)
    np.testing.assert_allclose(v3[:, [0, 2]], v2, rtol=1e-12, atol=1e-15)
    assert np.all(v3[:, 1] == 0.0)


@pytest.mark.parametrize("m, n, word", [(0, 0, "m or n"), (-1, 1, "m"), (1.5, 1, "m"),
                                        (1, "x", "n")])
def test_box_mode_bad_parameters(m, n, word):
    with pytest.raises(ValueError, match=word):
        g3.box_mode_omega(L, B, H, G, m, n)
    with pytest.raises(ValueError, match=word):
        g3.box_mode_velocity(sample(3), L, B, H, EPS, G, m, n)


def test_box_mode_bad_pos_and_depth():
    with pytest.raises(ValueError, match="pos"):
        g3.box_mode_velocity(np.zeros((3, 2)), L, B, H, EPS, G, 1, 1)
    with pytest.raises(ValueError, match="depth"):
        g3.box_mode_omega(L, B, 0.0, G, 1, 1)
    with pytest.raises(ValueError, match="breadth"):
        g3.box_mode_omega(L, -B, H, G, 1, 1)
