"""The one place that derives every resolution-dependent constant of a case (h, the
particle mass and volume, c0, B, the dt limits, the lattice's extent, ...): derive(case)
-> Derived, which the solver, the geometry and `parsph info` read.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

from .geometry3d import whole_count
from .schema import Case, CaseError, CFL_MAX, HDP_MIN, TABLE_KEYS, case_dim

# ---------------------------------------------------------------------------------------
# Derived constants: the one place
# ---------------------------------------------------------------------------------------

# Free-surface detection thresholds on the position divergence <div r> (= D inside the
# fluid; docs/theory.md §8.2): (splash below, candidate from, candidate up to). 2-D: the
# reference code's values, whose candidate range starts at the splash threshold (a particle
# below it with many neighbours counts as inner). 3-D: the DualSPHysics 3-D values 1.8 (with
# the neighbour-count ratio 0.4) and 2.75, every particle below 2.75 taking the scan test.
POSDIV_THRESHOLDS = {2: (0.4, 0.4, 1.75), 3: (1.8, 0.0, 2.75)}

# Tank dimensions are rounded to whole particle spacings; a rounding larger than this
# (relative) is reported as a warning.
ROUNDING_WARNING = 0.01


@dataclass(frozen=True)
class Derived:
    dim: int                 # dimension of the case, 2 (x-z) or 3 (x-y-z)
    h: float                 # smoothing length [m]
    support: float           # kernel support radius 2h [m]
    cell_size: float         # neighbour cell size 2h(1 + skin/2) [m]
    mass: float              # particle mass rho0 dp^D [kg] (2-D: per metre of span, kg/m)
    g_abs: float             # |g| [m/s^2]
    fill_depth: float        # H_fill [m]
    c0: float                # numerical speed of sound [m/s]
    B: float                 # Tait constant c0^2 rho0 / gamma [Pa]
    eta2: float              # (0.1 h)^2 regularisation [m^2]
    ddt_coef: float          # delta * 2h * c0 [m^2/s]
    ddt_gz: float            # rho0 |g_z| / B [1/m]
    hpdc_rate: float         # pi c0 / (2h) [1/s]
    dt_sound: float          # cfl * h / c0, the acoustic dt limit at rest [s]
    dt_min: float            # dt_min_coef * h / c0 [s]
    move_limit: float        # 0.9 * 2h: largest displacement of one step [m]
    rho_min: float           # [kg/m^3]
    rho_max: float           # [kg/m^3]
    wall_acceleration: bool  # dummy-wall pressure includes -a_wall
    shift_cap: float         # largest VCS/OPS shift of one step, h/20 [m]
    posdiv_splash: float     # <div r> below which a sparse particle is splash [-]
    posdiv_candidate_low: float    # free-surface candidates: <div r> in [low, high) [-]
    posdiv_candidate_high: float
    tank_extent: tuple       # tank interior (length[, breadth], height) on the lattice [m]
    filled_depth: float      # depth of the fluid lattice, whole rows of dp below fluid.depth [m]


def derive(case: Case) -> Derived:
    p, ph, tk = case.particles, case.physics, case.tank
    h = p.hdp * p.dp
    support = 2.0 * h
    g_abs = math.hypot(*ph.gravity)
    fill_depth = case.fluid.depth
    dim = case_dim(case)
    if p.hdp < HDP_MIN:
        ksum, neighbours = lattice_kernel_sum(p.hdp, dim)
        at_min = lattice_kernel_sum(HDP_MIN, dim)[0]
        raise CaseError(f"particles.hdp = {p.hdp:g}: below {HDP_MIN:g} the kernel sum of the "
                        f"initial lattice departs fast from 1 (here {ksum:.4g}, {neighbours} "
                        f"neighbours within 2h on the {dim}-D lattice; {at_min:.4g} at hdp = "
                        f"{HDP_MIN:g}), so the reference density rhoref would be about "
                        f"{ksum * ph.rho0:.0f} kg/m^3 for physics.rho0 = {ph.rho0:g}; use "
                        f"hdp >= {HDP_MIN:g} (docs/theory.md §1)")
    if case.time.cfl > CFL_MAX:
        raise CaseError(f"time.cfl = {case.time.cfl:g}: above {CFL_MAX:g}, the measured "
                        f"stability bound of the time step (docs/theory.md §10.1): acoustic "
                        f"noise grows within a few hundred steps and the particles scatter, "
                        f"though the run may go on; use cfl <= {CFL_MAX:g} (default 0.2)")
    extent = lattice_extent(case)
    if tk.shape in ("rectangular", "box"):
        if fill_depth > extent[-1] * (1 + 1e-9):
            raise CaseError(f"fluid.depth = {fill_depth} m is above the tank height "
                            f"tank.height = {extent[-1]:g} m")
        if case.fluid.fill == "column" and case.fluid.column_width > extent[0] * (1 + 1e-9):
            raise CaseError(f"fluid.column_width = {case.fluid.column_width} m is wider than "
                            f"tank.length = {extent[0]:g} m")
        if tk.shape == "box" and case.fluid.initial_velocity == "standing_wave":
            raise CaseError("fluid.initial_velocity: 'standing_wave' needs tank.shape = "
                            "'rectangular' (a box takes 'box_mode')")
    else:
        if fill_depth > 2 * tk.radius:
            raise CaseError(f"fluid.depth = {fill_depth} m exceeds the tank diameter "
                            f"{2 * tk.radius} m")
        if case.fluid.initial_velocity != "rest":
            raise CaseError("fluid.initial_velocity: 'standing_wave' needs tank.shape = "
                            "'rectangular'")
        if case.fluid.fill != "level":
            raise CaseError("fluid.fill: 'column' needs tank.shape = 'rectangular'")
    if tk.wall_layers * p.dp < support * (1 - 1e-9):
        raise CaseError(f"tank.wall_layers = {tk.wall_layers}: the wall is "
                        f"{tk.wall_layers * p.dp:g} m thick, thinner than the kernel support "
                        f"2h = {support:g} m (need at least {math.ceil(support / p.dp - 1e-9)})")
    if ph.sound_speed > 0:
        c0 = ph.sound_speed
    else:
        if g_abs == 0:
            raise CaseError("physics.sound_speed: must be given when gravity is zero")
        c0 = ph.coef_sound * math.sqrt(g_abs * fill_depth)
    B = c0 * c0 * ph.rho0 / ph.gamma
    lim = case.limits
    if not lim.rho_min_ratio < 1.0 < lim.rho_max_ratio:
        raise CaseError("limits.rho_min_ratio < 1 < limits.rho_max_ratio is required")
    sc = case.scheme
    if sc.divergence == "vem+" and sc.vem_plus_laplacian == "nested":
        if sc.vem_plus_solver != "cg":
            raise CaseError("scheme.vem_plus_laplacian = 'nested' needs scheme.vem_plus_solver "
                            "= 'cg' (the nested operator has no one-sweep form)")
        if sc.vem_plus_source == "fluid":
            raise CaseError("scheme.vem_plus_source = 'fluid' does not go with "
                            "vem_plus_laplacian = 'nested', whose divergence is the "
                            "fluid-and-wall one ('all')")
    moving = motion_is_moving(case)
    wa = case.scheme.wall_acceleration
    splash, low, high = POSDIV_THRESHOLDS[dim]
    return Derived(
        dim=dim, h=h, support=support, cell_size=support + case.scheme.skin * h,
        mass=ph.rho0 * p.dp ** dim, g_abs=g_abs, fill_depth=fill_depth, c0=c0, B=B,
        eta2=(0.1 * h) ** 2, ddt_coef=case.scheme.delta * support * c0,
        ddt_gz=ph.rho0 * abs(ph.gravity[-1]) / B, hpdc_rate=math.pi * c0 / support,
        dt_sound=case.time.cfl * h / c0, dt_min=case.time.dt_min_coef * h / c0,
        move_limit=0.9 * support, rho_min=lim.rho_min_ratio * ph.rho0,
        rho_max=lim.rho_max_ratio * ph.rho0,
        wall_acceleration=(wa == "on") or (wa == "auto" and moving),
        shift_cap=h / 20.0, posdiv_splash=splash, posdiv_candidate_low=low,
        posdiv_candidate_high=high, tank_extent=extent,
        filled_depth=whole_rows(fill_depth, p.dp) * p.dp)


def lattice_kernel_sum(hdp: float, dim: int):
    """(sum_j W_ij dp^D, neighbours within 2h) of a particle of the infinite square (2-D)
    or cubic (3-D) lattice of spacing dp, self term included, for h = hdp dp: 1 for an
    exact kernel integral; the basis of HDP_MIN (docs/theory.md §1)."""
    from .kernels.wendland import kernel_constants, wendland_w
    w = wendland_w.py_func          # the plain-Python kernel: no compilation for a message
    a = kernel_constants(hdp, dim)[0]   # dp = 1, h = hdp
    n = math.ceil(2.0 * hdp)
    total, neighbours = 0.0, -1     # the particle itself is not its neighbour
    for offset in itertools.product(range(-n, n + 1), repeat=dim):
        r = math.sqrt(sum(i * i for i in offset))
        if r < 2.0 * hdp:
            total += w(r, 1.0 / hdp, a)
            neighbours += 1
    return total, neighbours


def whole_rows(length, dp):
    """Lattice rows (i + 1/2) dp strictly below `length` (the fill rule of parsph.geometry)."""
    return max(math.ceil(length / dp - 0.5 - 1e-9), 0)


def lattice_extent(case: Case) -> tuple:
    """The interior (length[, breadth], height) of a rectangular tank or box as the wall
    lattice builds it: each dimension rounded to a whole number of particle spacings (at
    least one), so that the walls meet at the edges and corners without a hole. For round
    tanks the breadth (cylinder) alone is rounded; () for the 2-D circle. The rule is
    parsph.geometry3d.whole_count (an exact half to the even count)."""
    tk, dp = case.tank, case.particles.dp

    def rounded(value):
        used = whole_count(value, dp) * dp
        return value if abs(used - value) <= 1e-9 * value else used

    if tk.shape == "rectangular":
        return (rounded(tk.length), rounded(tk.height))
    if tk.shape == "box":
        return (rounded(tk.length), rounded(tk.breadth), rounded(tk.height))
    if tk.shape == "cylinder":
        return (rounded(tk.breadth),)
    return ()


def lattice_rounding(case: Case):
    """[(key, given, used)] of the tank dimensions the lattice rounds (relative change
    above 1e-9), for `parsph info` and the warning at the start of a run."""
    tk = case.tank
    keys = {"rectangular": ("length", "height"), "box": ("length", "breadth", "height"),
            "cylinder": ("breadth",)}.get(tk.shape, ())
    out = []
    for key, used in zip(keys, lattice_extent(case)):
        given = getattr(tk, key)
        if abs(used - given) > 1e-9 * given:
            out.append((f"tank.{key}", given, used))
    return out


def motion_is_moving(case: Case) -> bool:
    m = case.motion
    tables = [getattr(m, key) for key in TABLE_KEYS]
    harmonics = (m.roll, m.sway, m.heave, m.rotation_x, m.rotation_z, m.translation_y)
    return any(t.file for t in tables) or any(h.amplitude != 0 for h in harmonics)


def resolve_path(case: Case, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else Path(case.source_dir) / p
