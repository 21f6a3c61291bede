"""Case files: TOML -> frozen dataclasses, validation, and the one place that derives
every resolution-dependent constant.

The schema below is the single source of truth for the case-file keys: the loader, the
`--set` overrides, `parsph info` and `docs/case-file.md` (``python -m parsph.config``)
are all generated from it.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .geometry3d import whole_count


class CaseError(ValueError):
    """A user mistake in a case file or an override: printed as one line, exit code 2."""


def _key(default, unit="", doc="", choices=None, minimum=None, positive=False, length=None):
    return field(default=default, metadata=dict(unit=unit, doc=doc, choices=choices,
                                                minimum=minimum, positive=positive,
                                                length=length))


# Probe and gauge names become the HDF5 datasets pressure_<name> / elevation_<name> of the
# time series and may become file names (analysis scripts): a '/' would make an HDF5 group,
# other characters break file names or command lines. NAME_RULE says NAME_PATTERN in words.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
NAME_MAX_LENGTH = 64
NAME_RULE = (f"allowed: ASCII letters, digits, `_`, `-` and `.`, not starting with `-` or "
             f"`.`, at most {NAME_MAX_LENGTH} characters, unique among the probes and gauges")

# Smallest h/dp. The kernel sum of the initial lattice, sum_j W_ij dp^D (lattice_kernel_sum;
# 1 for an exact quadrature of the kernel), is what rhoref and every kernel-sum density (VCS,
# the diagnostics) are made of. For hdp in [1, 3] it is within 3.8 % of 1 in 2-D (3.4 % in
# 3-D), the largest at hdp = 1; below 1 it grows fast as the support 2h loses neighbours:
# 2-D 1.058 at 0.9, 1.254 at 0.7, 2.228 at 0.5 (no neighbour left), 3-D 1.066, 1.406,
# 3.342 (docs/theory.md §1, the table computed by lattice_kernel_sum).
HDP_MIN = 1.0

# Largest time.cfl: the stability bound of the time step, measured (docs/theory.md §10.1,
# the table) by `parsph run CASE -o OUT --t-end T --set time.cfl=C [--set particles.hdp=H]`
# as the run's mean <div u> rms (divu_rms) over that of cfl = 0.2. δR-SPH: 1.00 at cfl 0.8
# in the 2-D hydrostatic tank (runs/hydrostatic.toml, 2 s) at hdp 1, 1.5 and 2, in the 3-D
# one (hdp 1.5, 0.6 s) and in runs/demo.toml (2 s); 35 at 0.82 (hdp 1.5), 63 at 0.85 (hdp
# 2), 48 at 0.85 (demo), 36 at 0.9 (3-D, 0.3 s); at 2 the demo loses 1.4 % of its
# particles in 16 steps. All schemes on (demo): 0.96 at 0.8, 1.4 at 0.9, 51 at 1.
CFL_MAX = 0.8


# ---------------------------------------------------------------------------------------
# Schema. Each section is a frozen dataclass; every field's metadata documents the key.
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CaseSection:
    name: str = _key("case", doc="Short name of the case, used in logs and output attributes.")
    description: str = _key("", doc="Free text describing the case.")


@dataclass(frozen=True)
class TimeSection:
    t_end: float = _key(1.0, "s", "Simulated end time.", positive=True)
    cfl: float = _key(0.2, "-", f"CFL coefficient of the variable time step (docs/theory.md "
                      f"§10.1); at most {CFL_MAX:g}, the measured stability bound: above it "
                      f"acoustic noise grows within a few hundred steps and the particles "
                      f"scatter.", positive=True)
    dt_min_coef: float = _key(0.05, "-", "Smallest allowed dt as a fraction of h/c0; a smaller "
                              "CFL dt is raised to it and counted.", positive=True)
    max_steps: int = _key(0, "-", "Stop after this many steps (0 = no limit).", minimum=0)
    wall_budget: float = _key(0.0, "s (wall)", "Wall-clock budget of this job: once a step "
                              "ends past it, the run writes a checkpoint and exits 0, to be "
                              "continued with `parsph restart` (0 = no budget).", minimum=0.0)


@dataclass(frozen=True)
class OutputSection:
    timeseries_every: float = _key(0.01, "s", "Interval of the diagnostics rows in "
                                   "OUT/timeseries.h5.", positive=True)
    fields_every: float = _key(0.0, "s", "Interval of the particle-field snapshots in "
                               "OUT/fields/ (0 = none; a final snapshot is always written).",
                               minimum=0.0)
    progress_every: float = _key(5.0, "s (wall)", "Wall-clock interval of the progress line.",
                                 positive=True)


@dataclass(frozen=True)
class CheckpointSection:
    every_sim_time: float = _key(0.0, "s", "Checkpoint at t = k * every_sim_time (0 = off).",
                                 minimum=0.0)
    every_wall_time: float = _key(0.0, "s (wall)", "Checkpoint when this much wall time has "
                                  "passed since the last one (0 = off).", minimum=0.0)
    at_end: bool = _key(True, "-", "Checkpoint at the end of the run (t_end or max_steps), so "
                        "it can be extended with `parsph restart OUT --t-end T`.")
    keep: int = _key(3, "-", "Keep the newest `keep` checkpoints in OUT/checkpoints/; older "
                     "ones are deleted.", minimum=1)


@dataclass(frozen=True)
class PhysicsSection:
    rho0: float = _key(1000.0, "kg/m^3", "Reference density of the liquid.", positive=True)
    gravity: tuple = _key((0.0, -9.81), "m/s^2", "Gravity in the fixed world frame: (x, z) in "
                          "2-D, (x, y, z) in 3-D (not given: -9.81 m/s^2 along -z).",
                          length="D")
    gamma: float = _key(7.0, "-", "Exponent of the Tait equation of state.", positive=True)
    coef_sound: float = _key(20.0, "-", "c0 = coef_sound * sqrt(|g| * H_fill) when "
                             "sound_speed is 0.", positive=True)
    sound_speed: float = _key(0.0, "m/s", "Numerical speed of sound c0; 0 = derive it from "
                              "coef_sound.", minimum=0.0)
    nu: float = _key(0.0, "m^2/s", "Kinematic viscosity of the laminar viscous term "
                     "(0 = inviscid).", minimum=0.0)
    alpha: float = _key(0.0, "-", "Monaghan artificial-viscosity coefficient (0 = off).",
                        minimum=0.0)
    no_slip: bool = _key(False, "-", "No-slip walls for the laminar viscous term (needs nu > "
                         "0): a wall particle enters it with the fluid's velocity mirrored "
                         "through the wall, 2 u_wall - (kernel average of the fluid around "
                         "it) (Adami et al. 2012, docs/theory.md §9.5); false = with its own "
                         "velocity u_wall.")


@dataclass(frozen=True)
class ParticlesSection:
    dp: float = _key(0.004, "m", "Initial particle spacing.", positive=True)
    hdp: float = _key(2.0, "-", f"Smoothing length over spacing, h = hdp * dp; at least "
                      f"{HDP_MIN:g}: below, the kernel sum of the initial lattice, and with "
                      f"it rhoref, departs fast from 1 (2-D: 1.038 at hdp = 1, 1.058 at 0.9, "
                      f"2.228 at 0.5; docs/theory.md §1).", positive=True)


@dataclass(frozen=True)
class SchemeSection:
    delta: float = _key(0.1, "-", "Coefficient of the Fourtakas density-diffusion term "
                        "(docs/theory.md §3; 0 = off).", minimum=0.0)
    beta0: float = _key(15.0, "-", "Coefficient of the Riemann dissipation limiter "
                        "(docs/theory.md §4.1).", minimum=0.0)
    wall_acceleration: str = _key("auto", "-", "Include the wall acceleration in the dummy-wall "
                                  "pressure, p_w = sum (p_f + rho_f (g - a_w).r_wf) W / sum W "
                                  "(Adami et al. 2012). 'auto' = on for moving tanks; 'off' "
                                  "reproduces DualSPHysics+.", choices=("auto", "on", "off"))
    divergence: str = _key("none", "-", "Velocity-divergence error mitigation: 'vem' (Khayyer et "
                           "al. 2023, docs/theory.md §5) or 'vem+' (the paper's VEM+: p_VEM plus the "
                           "secondary pressure p_VEM-II of an explicit PPE, §12).",
                           choices=("none", "vem", "vem+"))
    vem_threshold: float = _key(0.05, "-", "Cap of |a_VEM| as a fraction of |a| (gravity "
                                "excluded); 0 = no cap.", minimum=0.0)
    vem_plus_pressure: str = _key("sum", "-", "VEM+: 'sum' accelerates with p_VEM + p_VEM-II "
                                  "(the paper's eq. 2-4), 'secondary' with p_VEM-II alone.",
                                  choices=("sum", "secondary"))
    vem_plus_source: str = _key("auto", "-", "VEM+: divergence in the PPE source, 'fluid' = "
                                "VEM's fluid-neighbour divergence (docs/theory.md §5.1), 'all' = "
                                "fluid and wall neighbours with the wall velocity (the divu "
                                "diagnostic); 'auto' = 'all' for the nested operator, 'fluid' "
                                "otherwise.", choices=("auto", "fluid", "all"))
    vem_plus_laplacian: str = _key("morris", "-", "VEM+: the discrete div(grad p / rho) of eq. 4, "
                                   "'morris' = the Morris/Cummins Laplacian of VCS (docs/theory.md "
                                   "§7.1); 'nested' = parsph's SPH divergence of its SPH gradient "
                                   "(§12.6), so that a converged solve removes the fluid-and-wall "
                                   "divergence; needs vem_plus_solver = 'cg'.",
                                   choices=("morris", "nested"))
    vem_plus_wall_vicinity: str = _key("dirichlet", "-", "VEM+: 'dirichlet' = p_VEM-II = 0 on "
                                       "wall-vicinity particles (category 4, as VCS §7.3); "
                                       "'solve' = they take the Jacobi step like inner "
                                       "particles (walls hold the Shepard average).",
                                       choices=("dirichlet", "solve"))
    vem_plus_diagonal: str = _key("auto", "-", "VEM+: 'wc' = the weakly-compressible diagonal "
                                  "1/(rho0 c0^2 dt^2) (docs/theory.md §12.1, option B); 'none' = the "
                                  "paper's eq. 4 as written (option A); 'auto' = 'wc' for the "
                                  "one-sweep solver, 'none' for the converged one.",
                                  choices=("auto", "wc", "none"))
    vem_plus_gradient: str = _key("vem", "-", "VEM+: the acceleration of its pressure, 'vem' = "
                                  "VEM's symmetric / tensile-instability-control form "
                                  "(docs/theory.md §5.2), 'corrected' = the L-corrected "
                                  "difference gradient -(1/rho) L sum V (P_j - P_i) grad W, exact "
                                  "for linear P and blind to a constant one.",
                                  choices=("vem", "corrected"))
    vem_plus_solver: str = _key("jacobi1", "-", "VEM+: how eq. 4 is solved each step: "
                                "'jacobi1' = one Jacobi sweep from the previous step's p_VEM-II "
                                "(docs/theory.md §12); 'cg' = preconditioned conjugate gradients, "
                                "warm-started from it, to vem_plus_tol (p = 0 on free-surface "
                                "and splash particles, homogeneous Neumann at the walls).",
                                choices=("jacobi1", "cg"))
    vem_plus_tol: float = _key(1e-6, "-", "VEM+ with vem_plus_solver = 'cg': relative residual "
                               "||b - A p|| / ||b|| to reach each step.", positive=True)
    vem_plus_max_iter: int = _key(2000, "-", "VEM+ with vem_plus_solver = 'cg': at most this many "
                                  "iterations a step (the step goes on with the last iterate; "
                                  "the time series records iterations and residual).",
                                  minimum=1)
    hpdc: bool = _key(False, "-", "Hyperbolic/parabolic divergence cleaning (Fourtakas et al. "
                      "2023, docs/theory.md §6): the psi field, -grad psi in the momentum equation.")
    vcs: bool = _key(False, "-", "Volume-conservation shifting (Khayyer et al. 2023, docs/theory.md "
                     "§7): one Jacobi step per time step of the kernel-sum-density PPE.")
    shifting: str = _key("none", "-", "Particle shifting: 'ops' = optimized particle shifting "
                         "(docs/theory.md §8.4).", choices=("none", "ops"))
    skin: float = _key(0.1, "h", "Extra width of the neighbour cells beyond 2h, so one sort per "
                       "step stays valid through the predictor (re-sorted if exceeded).",
                       positive=True)


@dataclass(frozen=True)
class TankSection:
    shape: str = _key("rectangular", "-", "Tank shape; it sets the dimension of the case: "
                      "'rectangular' and 'circular' are 2-D (x-z plane), 'box' (a rectangular "
                      "tank with a breadth) and 'cylinder' (the circular tank extruded along y "
                      "between flat end walls) are 3-D.",
                      choices=("rectangular", "circular", "box", "cylinder"))
    length: float = _key(0.9, "m", "Rectangular tank and box: interior length (x), rounded "
                         "to whole particle spacings (docs/theory.md §13.2).", positive=True)
    breadth: float = _key(0.062, "m", "Box and cylinder (3-D): interior breadth (y), rounded "
                          "to whole particle spacings.", positive=True)
    height: float = _key(0.508, "m", "Rectangular tank and box: interior height (z), rounded "
                         "to whole particle spacings.", positive=True)
    x_left: float = _key(float("nan"), "m", "Rectangular tank and box: x of the left wall "
                         "surface (default -length/2, i.e. centred on x = 0).")
    y_front: float = _key(float("nan"), "m", "Box and cylinder: y of the front wall surface "
                          "(default -breadth/2, i.e. centred on y = 0).")
    closed_top: bool = _key(True, "-", "Rectangular tank and box: lid on top.")
    radius: float = _key(0.15, "m", "Circular tank and cylinder: inner radius.", positive=True)
    centre: tuple = _key((0.0, 0.15), "m", "Circular tank and cylinder: centre (x, z) (the "
                         "cylinder's axis is parallel to y through it).", length=2)
    wall_layers: int = _key(4, "-", "Layers of dummy wall particles; their thickness "
                            "wall_layers*dp must be at least the kernel support 2h.", minimum=1)


@dataclass(frozen=True)
class FluidSection:
    fill: str = _key("level", "-", "'level': water everywhere below `depth`; 'column': a "
                     "column of `column_width` against the left wall, up to `depth`.",
                     choices=("level", "column"))
    depth: float = _key(0.093, "m", "Fill level above the tank bottom (the still-water depth "
                        "H_fill used for c0 and the hydrostatic initial density).", positive=True)
    column_width: float = _key(1.0, "m", "fill = 'column': width of the water column.",
                               positive=True)
    initial_velocity: str = _key("rest", "-", "'rest'; 'standing_wave': the linear standing "
                                 "wave whose wavelength is the tank length (rectangular "
                                 "tank, docs/theory.md §13.5); 'box_mode': the linear (m, n) "
                                 "sloshing mode `mode` of a box tank.",
                                 choices=("rest", "standing_wave", "box_mode"))
    mode: tuple = _key((1.0, 0.0), "-", "initial_velocity = 'box_mode': the mode (m, n), "
                       "wavenumbers m pi / length along x and n pi / breadth along y.",
                       length=2)
    wave_epsilon: float = _key(0.1, "-", "initial_velocity = 'standing_wave': steepness "
                               "epsilon of the wave.", minimum=0.0)


@dataclass(frozen=True)
class RollTableSection:
    file: str = _key("", "-", "Roll-angle table (time [s], angle [deg]); relative paths are "
                     "relative to the case file. Empty = no table.")
    after_end: str = _key("hold", "-", "Past the table's end: 'hold' the last angle, or 'fit' "
                          "a sinusoid fitted to the table from `fit_from` on.",
                          choices=("hold", "fit"))
    fit_from: float = _key(1.0, "s", "Start of the window of the sinusoid fit.", minimum=0.0)
    derivative_step: float = _key(1e-3, "s", "Step of the centred differences that give the "
                                  "angular velocity and acceleration of the table motion.",
                                  positive=True)


@dataclass(frozen=True)
class HarmonicSection:
    amplitude: float = _key(0.0, "m or deg", "Amplitude (metres for sway/heave, degrees for "
                            "roll); 0 = this motion is off.")
    period: float = _key(1.0, "s", "Period.", positive=True)
    phase: float = _key(0.0, "deg", "Phase at t = 0.")
    ramp_periods: float = _key(0.0, "-", "Smooth start-up ramp 0.5(1-cos(pi t / (n T))) over "
                               "n periods (0 = none).", minimum=0.0)


@dataclass(frozen=True)
class MotionSection:
    pivot: tuple = _key((0.0, 0.0), "m", "Centre of rotation in the tank frame: (x, z) in 2-D, "
                        "(x, y, z) in 3-D (not given: the origin).", length="D")
    roll_table: RollTableSection = field(default_factory=RollTableSection)
    roll: HarmonicSection = field(default_factory=HarmonicSection)
    sway: HarmonicSection = field(default_factory=HarmonicSection)
    heave: HarmonicSection = field(default_factory=HarmonicSection)
    rotation_x_table: RollTableSection = field(default_factory=RollTableSection)
    rotation_x: HarmonicSection = field(default_factory=HarmonicSection)
    rotation_z_table: RollTableSection = field(default_factory=RollTableSection)
    rotation_z: HarmonicSection = field(default_factory=HarmonicSection)
    translation_y: HarmonicSection = field(default_factory=HarmonicSection)


@dataclass(frozen=True)
class LimitsSection:
    rho_min_ratio: float = _key(0.7, "-", "Fluid particles with rho < ratio*rho0 are removed.",
                                positive=True)
    rho_max_ratio: float = _key(1.3, "-", "Fluid particles with rho > ratio*rho0 are removed.",
                                positive=True)
    max_lost_fraction: float = _key(0.01, "-", "The run stops (exit 3) when more than this "
                                    "fraction of the fluid particles has been removed.",
                                    minimum=0.0)
    max_dt_min_steps: int = _key(1000, "-", "The run stops (exit 3) when the time step has "
                                 "been raised to dt_min (time.dt_min_coef) in more than this "
                                 "many steps: the CFL step collapsed, the flow is blowing up "
                                 "(0 = never stop for it).", minimum=0)
    domain_margin: float = _key(0.05, "m", "Margin of the simulation domain around the swept "
                                "tank; particles leaving the domain are removed.", minimum=0.0)
    check_memory: bool = _key(True, "-", "Before anything is built, `parsph run` and "
                              "`restart` estimate the peak memory per rank from the "
                              "particle counts (parsph/memory_model.py, "
                              "docs/performance.md) and refuse (exit 2) a case that would "
                              "not fit the memory this node has for each rank "
                              "(MemAvailable, a cgroup limit, `ulimit -v`); false skips "
                              "the check, for a user who knows the estimate is wrong for "
                              "the machine.")


@dataclass(frozen=True)
class ParallelSection:
    decomposition: str = _key("rcb", "-", "How the cell grid is shared between MPI ranks: "
                              "\"rcb\" (recursive coordinate bisection: each box is cut in "
                              "two, balancing the work, across the axis where the cut "
                              "leaves the smallest halos) or \"slabs\" (every cut across "
                              "x). Results do not depend on it, bit for "
                              "bit; it may change on restart.", choices=("rcb", "slabs"))
    rebalance_threshold: float = _key(1.05, "-", "The boxes are cut again when the largest "
                                      "rank's work exceeds this multiple of the mean "
                                      "(checked at every sort).", minimum=1.0)


@dataclass(frozen=True)
class ProbeSection:
    name: str = _key("probe", "-", f"Name; the time series gets `pressure_<name>`; "
                     f"{NAME_RULE}.")
    x: float = _key(0.0, "m", "Tank-frame x of the pressure probe.")
    y: float = _key(float("nan"), "m", "3-D: tank-frame y of the pressure probe (default: the "
                    "middle of the tank's breadth).")
    z: float = _key(0.0, "m", "Tank-frame z of the pressure probe.")
    diameter: float = _key(0.0, "m", "Sensor model (docs/theory.md §11.1): the diameter of "
                           "the sensor's circular face on the wall, centred on the probe "
                           "point; the probe reports the mean pressure over the face, dry "
                           "parts at 0 Pa (0 = a point probe). Needs the probe on a tank "
                           "wall.", minimum=0.0)
    offset_h: float = _key(0.0, "h", "Sensor model: the sampled point (or face) is moved "
                           "this many smoothing lengths into the fluid along the wall's "
                           "normal (peers read Sensor 1 at 0.6-1.5 h). Needs the probe on a "
                           "tank wall.", minimum=0.0)
    fluid_only: bool = _key(False, "-", "Sensor model: interpolate from fluid particles "
                            "only (default: fluid and wall particles).")
    window: float = _key(0.0, "s", "Sensor model: report the mean over the last `window` "
                         "seconds, integrated over every time step (0 = the instantaneous "
                         "value at each time-series row).", minimum=0.0)


@dataclass(frozen=True)
class GaugeSection:
    name: str = _key("gauge", "-", f"Name; the time series gets `elevation_<name>`; "
                     f"{NAME_RULE}.")
    x: float = _key(0.0, "m", "Tank-frame x of the vertical line along which the free-surface "
                    "elevation (tank-frame z) is measured.")
    y: float = _key(float("nan"), "m", "3-D: tank-frame y of that line (default: the middle of "
                    "the tank's breadth).")


@dataclass(frozen=True)
class ObstacleSection:
    name: str = _key("obstacle", "-", "Name, for messages.")
    lo: tuple = _key((0.0, 0.0, 0.0), "m", "Lower corner (x, y, z) of a rectangular obstacle "
                     "of wall particles standing inside a 3-D tank (tank frame).", length=3)
    hi: tuple = _key((0.0, 0.0, 0.0), "m", "Upper corner (x, y, z).", length=3)


@dataclass(frozen=True)
class Case:
    case: CaseSection = field(default_factory=CaseSection)
    time: TimeSection = field(default_factory=TimeSection)
    output: OutputSection = field(default_factory=OutputSection)
    checkpoint: CheckpointSection = field(default_factory=CheckpointSection)
    physics: PhysicsSection = field(default_factory=PhysicsSection)
    particles: ParticlesSection = field(default_factory=ParticlesSection)
    scheme: SchemeSection = field(default_factory=SchemeSection)
    tank: TankSection = field(default_factory=TankSection)
    fluid: FluidSection = field(default_factory=FluidSection)
    motion: MotionSection = field(default_factory=MotionSection)
    limits: LimitsSection = field(default_factory=LimitsSection)
    parallel: ParallelSection = field(default_factory=ParallelSection)
    probes: tuple = ()   # of ProbeSection, TOML [[probes]]
    gauges: tuple = ()   # of GaugeSection, TOML [[gauges]]
    obstacles: tuple = ()   # of ObstacleSection, TOML [[obstacles]]
    source_dir: str = "."  # directory of the case file, for relative paths (not a key)


_LISTS = {"probes": ProbeSection, "gauges": GaugeSection, "obstacles": ObstacleSection}


# ---------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------

def _type_name(t):
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string",
            tuple: "a list"}.get(t, str(t))


def _coerce(path, value, f):
    t = f.type if isinstance(f.type, type) else {"float": float, "int": int, "bool": bool,
                                                  "str": str, "tuple": tuple}[f.type]
    md = f.metadata
    if isinstance(value, BareWord) and t is not str:
        raise CaseError(f"{path}: {str(value)!r} is not a valid value; expected "
                        f"{_type_name(t)} in TOML syntax (only string keys take a word "
                        f"without quotes)")
    if isinstance(value, BareWord):
        value = str(value)
    if t is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CaseError(f"{path}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value) and not (math.isnan(value) and math.isnan(f.default)):
            raise CaseError(f"{path}: must be finite, got {value!r}")
    elif t is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseError(f"{path}: expected an integer, got {value!r}")
    elif t is bool:
        if not isinstance(value, bool):
            raise CaseError(f"{path}: expected true or false, got {value!r}")
    elif t is str:
        if not isinstance(value, str):
            raise CaseError(f"{path}: expected a string, got {value!r}")
        if md.get("choices") and value not in md["choices"]:
            raise CaseError(f"{path}: must be one of {', '.join(map(repr, md['choices']))}, "
                            f"got {value!r}")
    elif t is tuple:
        n = md.get("length")
        n = None if n == "D" else n      # checked against the dimension in case_from_dict
        if not isinstance(value, (list, tuple)) or (n and len(value) != n) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise CaseError(f"{path}: expected a list of {n} numbers, got {value!r}")
        value = tuple(float(v) for v in value)
    if md.get("positive") and not value > 0:
        raise CaseError(f"{path}: must be > 0, got {value!r}")
    if md.get("minimum") is not None and value < md["minimum"]:
        raise CaseError(f"{path}: must be >= {md['minimum']}, got {value!r}")
    return value


def _build(cls, raw, prefix):
    if not isinstance(raw, dict):
        raise CaseError(f"{prefix}: expected a table, got {raw!r}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    for k in raw:
        if k not in known:
            raise CaseError(f"{prefix}.{k}: unknown key" if prefix else f"{k}: unknown section")
    kwargs = {}
    for name, f in known.items():
        if name not in raw:
            continue
        path = f"{prefix}.{name}" if prefix else name
        if dataclasses.is_dataclass(f.default_factory if f.default_factory is not
                                    dataclasses.MISSING else None):
            kwargs[name] = _build(f.default_factory, raw[name], path)
        else:
            kwargs[name] = _coerce(path, raw[name], f)
    return cls(**kwargs)


def case_from_dict(raw: dict, source_dir: str = ".") -> Case:
    raw = dict(raw)
    raw.pop("derived", None)   # written by `parsph run` into OUT/run.toml; re-derived on load
    sections = {}
    for name, f in ((f.name, f) for f in dataclasses.fields(Case)):
        if name == "source_dir" or name not in raw:
            continue
        if name in _LISTS:
            items = raw[name]
            if not isinstance(items, list):
                raise CaseError(f"{name}: expected an array of tables ([[{name}]])")
            sections[name] = tuple(_build(_LISTS[name], it, f"{name}[{i}]")
                                   for i, it in enumerate(items))
        else:
            sections[name] = _build(f.default_factory, raw[name], name)
    for k in raw:
        if k not in {f.name for f in dataclasses.fields(Case)} or k == "source_dir":
            raise CaseError(f"{k}: unknown section")
    case = Case(**sections, source_dir=str(source_dir))
    for key in TABLE_KEYS:          # motion tables: resolved once, at load
        table = getattr(case.motion, key)
        if table.file and not Path(table.file).is_absolute():
            case = dataclasses.replace(case, motion=dataclasses.replace(
                case.motion, **{key: dataclasses.replace(
                    table, file=str((Path(source_dir) / table.file).resolve()))}))
    if math.isnan(case.tank.x_left):   # default: centred on x = 0, written out explicitly
        case = dataclasses.replace(case, tank=dataclasses.replace(
            case.tank, x_left=-0.5 * case.tank.length))
    _check_text(case)
    case = _resolve_dimension(case, raw)
    _check_inside_tank(case)
    _check_outside_obstacles(case)
    derive(case)  # validates the combination of keys
    return case


def case_dim(case: Case) -> int:
    """The dimension of the case: 3 for the 'box' and 'cylinder' tanks, 2 otherwise."""
    return 3 if case.tank.shape in ("box", "cylinder") else 2


TABLE_KEYS = ("roll_table", "rotation_x_table", "rotation_z_table")
MOTION_3D_ONLY = ("rotation_x_table", "rotation_x", "rotation_z_table", "rotation_z",
                  "translation_y")


def _resolve_dimension(case: Case, raw: dict) -> Case:
    """Fill in the dimension-dependent defaults (gravity, pivot, the y of the tank, probes
    and gauges) and check that vectors have D components and that 2-D cases use no 3-D
    key."""
    dim = case_dim(case)
    ph, m, tk = case.physics, case.motion, case.tank
    def given(section, key):
        return key in (raw.get(section) or {})

    if dim == 3 and not given("physics", "gravity"):
        ph = dataclasses.replace(ph, gravity=(0.0, 0.0, -9.81))
    if dim == 3 and not given("motion", "pivot"):
        m = dataclasses.replace(m, pivot=(0.0, 0.0, 0.0))
    for path, value in (("physics.gravity", ph.gravity), ("motion.pivot", m.pivot)):
        if len(value) != dim:
            raise CaseError(f"{path}: expected {dim} numbers for a {dim}-D case "
                            f"(tank.shape = {tk.shape!r}), got {list(value)}")
    if dim == 2:
        # a 2-D tank has no breadth: these keys would be ignored. A resolved case
        # (OUT/run.toml, a checkpoint's) lists every key, these at their 2-D values, which
        # are therefore accepted.
        if given("tank", "breadth") and tk.breadth != TankSection.breadth:
            raise CaseError(f"tank.breadth = {tk.breadth:g} m: tank.shape = {tk.shape!r} is "
                            f"2-D (x-z plane) and has no breadth (use 'box' or 'cylinder' "
                            f"for a 3-D tank)")
        if given("tank", "y_front") and not (math.isnan(tk.y_front)
                                             or tk.y_front == -0.5 * tk.breadth):
            raise CaseError(f"tank.y_front = {tk.y_front:g} m: tank.shape = {tk.shape!r} is "
                            f"2-D (x-z plane) and has no front wall (use 'box' or "
                            f"'cylinder' for a 3-D tank)")
        for key in MOTION_3D_ONLY:
            sec = getattr(m, key)
            if getattr(sec, "file", "") or getattr(sec, "amplitude", 0.0):
                raise CaseError(f"motion.{key}: a 3-D motion, but tank.shape = {tk.shape!r} "
                                f"is 2-D (use 'box' or 'cylinder')")
        for name in ("probes", "gauges"):
            for i, item in enumerate(getattr(case, name)):
                if not (math.isnan(item.y) or item.y == 0.0):
                    raise CaseError(f"{name}[{i}].y: a 2-D case lies in the plane y = 0 "
                                    f"(tank.shape = {tk.shape!r}), got y = {item.y:g}")
    if math.isnan(tk.y_front):
        tk = dataclasses.replace(tk, y_front=-0.5 * tk.breadth)
    middle = 0.0 if dim == 2 else tk.y_front + 0.5 * tk.breadth
    case = dataclasses.replace(case, **{
        name: tuple(dataclasses.replace(item, y=middle) if math.isnan(item.y) else item
                    for item in getattr(case, name)) for name in ("probes", "gauges")})
    if dim == 2 and case.obstacles:
        raise CaseError("obstacles: obstacles need a 3-D tank (tank.shape 'box' or "
                        "'cylinder')")
    for i, ob in enumerate(case.obstacles):
        if not all(h > l for l, h in zip(ob.lo, ob.hi)):
            raise CaseError(f"obstacles[{i}] ({ob.name}): hi must exceed lo in x, y and z, "
                            f"got lo = {list(ob.lo)}, hi = {list(ob.hi)}")
    if case.fluid.initial_velocity == "box_mode" and tk.shape != "box":
        raise CaseError("fluid.initial_velocity: 'box_mode' needs tank.shape = 'box'")
    if ph.no_slip and ph.nu == 0.0:
        raise CaseError("physics.no_slip: no-slip walls act through the laminar viscous "
                        "term; set physics.nu > 0 (water: 1e-6 m^2/s)")
    return dataclasses.replace(case, physics=ph, motion=m, tank=tk)


def _check_inside_tank(case: Case) -> None:
    """Probes and gauges must lie in the tank (walls included): one outside would record
    NaN for the whole run."""
    tk = case.tank
    tol = 1e-9 * max(tk.length, tk.height, tk.radius)
    ext = lattice_extent(case)
    box = tk.shape in ("rectangular", "box")
    three = case_dim(case) == 3
    y_lo, y_hi = (tk.y_front, tk.y_front + ext[1 if box else 0]) if three else (0.0, 0.0)
    y_text = f"y in [{y_lo:g}, {y_hi:g}] m, " if three else ""
    if box:
        x_lo, x_hi = tk.x_left, tk.x_left + ext[0]
    else:
        x_lo, x_hi = tk.centre[0] - tk.radius, tk.centre[0] + tk.radius
    for i, pr in enumerate(case.probes):
        y = pr.y if three else 0.0
        in_y = y_lo - tol <= y <= y_hi + tol
        if box:
            inside = (x_lo - tol <= pr.x <= x_hi + tol and -tol <= pr.z <= ext[-1] + tol
                      and in_y)
            where = f"the tank is x in [{x_lo:g}, {x_hi:g}] m, {y_text}z in [0, {ext[-1]:g}] m"
        else:
            inside = (math.hypot(pr.x - tk.centre[0], pr.z - tk.centre[1]) <= tk.radius + tol
                      and in_y)
            where = (f"the tank is the circle of radius {tk.radius:g} m about {tk.centre}"
                     + (f", {y_text[:-2]}" if three else ""))
        if not inside:
            point = f"({pr.x:g}, {pr.y:g}, {pr.z:g})" if three else f"({pr.x:g}, {pr.z:g})"
            raise CaseError(f"probes[{i}] ({pr.name}): {point} m is outside "
                            f"the tank ({where})")
    for i, ob in enumerate(case.obstacles):
        if box:
            lo_t, hi_t = (x_lo, y_lo, 0.0), (x_hi, y_hi, ext[-1])
        else:   # the cylinder: the obstacle's (x, z) corners within the circle
            lo_t, hi_t = (x_lo, y_lo, tk.centre[1] - tk.radius), (x_hi, y_hi,
                                                                 tk.centre[1] + tk.radius)
        if not all(l - tol <= a and b <= h + tol for a, b, l, h in zip(ob.lo, ob.hi, lo_t,
                                                                       hi_t)):
            raise CaseError(f"obstacles[{i}] ({ob.name}): lo = {list(ob.lo)}, hi = "
                            f"{list(ob.hi)} m reaches outside the tank interior "
                            f"{[round(v, 9) for v in lo_t]} .. {[round(v, 9) for v in hi_t]} m")
    for i, g in enumerate(case.gauges):
        y = g.y if three else 0.0
        if not (x_lo - tol <= g.x <= x_hi + tol and y_lo - tol <= y <= y_hi + tol):
            at = f"(x, y) = ({g.x:g}, {g.y:g}) m" if three else f"x = {g.x:g} m"
            raise CaseError(f"gauges[{i}] ({g.name}): {at} is outside the tank "
                            f"(x in [{x_lo:g}, {x_hi:g}] m{', ' + y_text[:-2] if three else ''})")


def _strings(node, path=""):
    """(key path, value) of every string of a case_to_dict tree, e.g. ('probes[2].name', ..)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _strings(v, f"{path}.{k}" if path else k)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _strings(v, f"{path}[{i}]")
    elif isinstance(node, str):
        yield path, node


def _check_text(case: Case) -> None:
    """The strings of a case end up in OUT/run.toml, the log and HDF5 attributes: each must
    be UTF-8 text (a --set value or a path from the command line may carry undecodable
    bytes, which Python keeps as surrogates and no UTF-8 file can hold); the case name one
    line of printable text (it opens the log's start line, which `parsph status --pieces`
    parses line by line); the probe and gauge names as NAME_RULE says (dataset names)."""
    for path, value in _strings(case_to_dict(case)):
        try:
            data = value.encode("utf-8", "surrogateescape")
        except UnicodeEncodeError as e:
            raise CaseError(f"{path}: not UTF-8 text (character {e.start})") from None
        why = not_utf8(data)
        if why:
            raise CaseError(f"{path}: {why}")
    if not case.case.name.isprintable():
        raise CaseError(f"case.name = {case.case.name!r}: must be one line of printable "
                        f"characters (it heads the log's start line)")
    seen = {}
    for section in ("probes", "gauges"):
        for i, item in enumerate(getattr(case, section)):
            key = f"{section}[{i}].name"
            if not (NAME_PATTERN.fullmatch(item.name) and len(item.name) <= NAME_MAX_LENGTH):
                raise CaseError(f"{key} = {item.name!r}: not a valid name; it becomes an HDF5 "
                                f"dataset name in the time series ({NAME_RULE})")
            if item.name in seen:
                raise CaseError(f"{key} = {item.name!r}: the name of {seen[item.name]} "
                                f"already; probe and gauge names must be unique")
            seen[item.name] = key


def tank_bottom(case: Case) -> float:
    """Tank-frame z of the tank's floor (its lowest interior point) [m]."""
    tk = case.tank
    return 0.0 if tk.shape in ("rectangular", "box") else tk.centre[1] - tk.radius


def _check_outside_obstacles(case: Case) -> None:
    """No probe inside an obstacle's body: there the pressure field is the wall particles'
    (or nothing, in a hollow obstacle), not the liquid's, and the probe reads 0 Pa. A probe
    on a face, where a sensor sits, is allowed: "inside" is deeper than half a spacing
    below every liquid face of the box as given (its first wall layer lies dp/2 inside the
    surface, and where a side is not a whole number of dp the lattice moves it by up to
    dp/2). A resting obstacle's bottom face is no liquid face (the floor)."""
    if not case.obstacles:
        return
    margin = 0.5 * case.particles.dp
    floor = tank_bottom(case)
    for i, pr in enumerate(case.probes):
        point = (pr.x, pr.y, pr.z)
        for j, ob in enumerate(case.obstacles):
            resting = abs(ob.lo[2] - floor) <= 1e-9 * case.particles.dp
            below = math.inf if resting else point[2] - ob.lo[2]
            depth = min(below, *(p - l for p, l in zip(point[:2], ob.lo[:2])),
                        *(h - p for p, h in zip(point, ob.hi)))
            if depth > margin:
                raise CaseError(f"probes[{i}] ({pr.name}): ({pr.x:g}, {pr.y:g}, {pr.z:g}) m "
                                f"is inside obstacles[{j}] ({ob.name}), {depth:.3g} m from its "
                                f"nearest liquid face (more than dp/2 = {margin:g} m): a probe "
                                f"in the solid reads 0 Pa; put it on a face or in the liquid")


class BareWord(str):
    """An override value that is not valid TOML (`--set scheme.divergence=vem`): taken as
    a string only by string keys."""


def parse_override(text: str):
    """`section.key=value` -> (['section', 'key'], value); value parsed as TOML, else str."""
    if "=" not in text:
        raise CaseError(f"--set {text}: expected section.key=value")
    key, value = text.split("=", 1)
    parts = key.strip().split(".")
    if len(parts) < 2 or not all(parts):
        raise CaseError(f"--set {text}: the key must be section.key")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = BareWord(value.strip())
    return parts, parsed


def apply_overrides(raw: dict, overrides) -> dict:
    raw = _deepcopy(raw)
    for text in overrides or ():
        parts, value = parse_override(text)
        node = raw
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise CaseError(f"--set {text}: {p} is not a section")
        node[parts[-1]] = value
    return raw


def _deepcopy(d):
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


def not_utf8(data: bytes) -> str:
    """'' if `data` is UTF-8 text, else why not, naming the first bad byte."""
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as e:
        return f"not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})"
    return ""


def read_utf8(path) -> str:
    """The text of a file the user gives (case file, motion table); CaseError naming the
    file if it cannot be read or is not UTF-8 (TOML is UTF-8 by definition)."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise CaseError(f"{path}: cannot read it ({e.strerror})") from None
    why = not_utf8(data)
    if why:
        raise CaseError(f"{path}: {why}")
    return data.decode("utf-8")


def read_case_raw(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CaseError(f"{path}: case file not found")
    try:
        return tomllib.loads(read_utf8(path))
    except tomllib.TOMLDecodeError as e:
        raise CaseError(f"{path}: not valid TOML ({e})") from None


def load_case(path, overrides=()) -> Case:
    raw = apply_overrides(read_case_raw(path), overrides)
    return case_from_dict(raw, source_dir=str(Path(path).resolve().parent))


def case_to_dict(case: Case) -> dict:
    out = {}
    for f in dataclasses.fields(Case):
        if f.name == "source_dir":
            continue
        v = getattr(case, f.name)
        if f.name in _LISTS:
            out[f.name] = [dataclasses.asdict(x) for x in v]
        else:
            out[f.name] = dataclasses.asdict(v)
    return _listify(out)


def _listify(d):
    if isinstance(d, dict):
        return {k: _listify(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_listify(v) for v in d]
    return d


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


# ---------------------------------------------------------------------------------------
# TOML writer (the resolved case, OUT/run.toml) and the key reference (docs/case-file.md)
# ---------------------------------------------------------------------------------------

def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(v, str):
        # a TOML basic string holds no raw control character (a multi-line description)
        return '"' + "".join(
            "\\" + c if c in '"\\' else f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7f
            else c for c in v) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def to_toml(d: dict, prefix="") -> str:
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                body = to_toml(item)
                tables.append(("[" + k + "]", None, body))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for t in tables:
        if len(t) == 3:
            out += f"\n[[{prefix}{t[0][1:-1]}]]\n" + t[2]
        else:
            k, v = t
            out += f"\n[{prefix}{k}]\n" + to_toml(v, prefix=f"{prefix}{k}.")
    return out


def case_reference_markdown() -> str:
    out = ["# Case-file reference", "",
           "Generated from `parsph/config.py` by `python -m parsph.config > docs/case-file.md`;",
           "a test checks that this file is up to date. Case files are TOML. Every key is",
           "optional; a key not listed here is an error. Any key can be overridden on the",
           "command line with `--set section.key=value` (value in TOML syntax).", ""]

    def section(cls, title):
        out.extend([f"## `[{title}]`", ""])
        doc = {"case": "Identification.", "time": "Time integration and stop conditions.",
               "output": "What is written, how often.",
               "checkpoint": "Restart files OUT/checkpoints/ckpt_<step>.h5 (parallel HDF5). "
                             "A run also checkpoints and exits 0 on SIGTERM or SIGUSR1 and "
                             "when `time.wall_budget` is used up. On `parsph restart` only "
                             "the keys of `[output]`, `[checkpoint]`, `[parallel]`, "
                             "`time.t_end`, `time.max_steps`, `time.wall_budget` and "
                             "`case.description` may change.",
               "physics": "Liquid properties, gravity, EOS.",
               "particles": "Resolution.", "scheme": "The numerical scheme (δR-SPH).",
               "tank": "Tank geometry, in the tank frame (x right, z up, bottom at z = 0).",
               "fluid": "Initial liquid.",
               "motion": "Prescribed rigid tank motion: x = R(t)(X − pivot) + pivot + s(t), "
                         "R = R_z R_y R_x (the rotation about x applied first); the angle "
                         "about y is the roll (table + harmonic; positive raises the +x "
                         "end, as in 2-D), s = (sway, translation_y, heave). 2-D cases "
                         "take the roll, sway and heave only.",
               "motion.roll_table": "Roll angle from a table (linear interpolation).",
               "motion.roll": "Harmonic roll (amplitude in degrees).",
               "motion.sway": "Harmonic horizontal displacement (amplitude in m).",
               "motion.heave": "Harmonic vertical displacement (amplitude in m).",
               "limits": "Particle removal and the lost-particle stop.",
               "parallel": "How the particles are shared between MPI ranks (no effect on "
                           "the results).",
               "probes": "Array of tables `[[probes]]`: pressure probes fixed to the tank.",
               "gauges": "Array of tables `[[gauges]]`: free-surface gauges fixed to the tank.",
               "obstacles": "Array of tables `[[obstacles]]` (3-D): rectangular obstacles "
                            "of wall particles, fixed to the tank; one standing on the "
                            "bottom (lo z = 0 in a box) has no wall particles under it.",
               "motion.rotation_x_table": "3-D: angle about x from a table (right-handed).",
               "motion.rotation_x": "3-D: harmonic rotation about x (amplitude in degrees, "
                                    "right-handed).",
               "motion.rotation_z_table": "3-D: angle about z from a table (right-handed).",
               "motion.rotation_z": "3-D: harmonic rotation about z (amplitude in degrees, "
                                    "right-handed).",
               "motion.translation_y": "3-D: harmonic displacement along y (amplitude in m)."}
        if title in doc:
            out.extend([doc[title], ""])
        out.append("| key | default | unit | meaning |")
        out.append("|---|---|---|---|")
        subs = []
        for f in dataclasses.fields(cls):
            if f.default_factory is not dataclasses.MISSING:
                subs.append((f.default_factory, f"{title}.{f.name}"))
                continue
            md = f.metadata
            meaning = md.get("doc", "")
            if md.get("choices"):
                meaning += " One of " + ", ".join(f"`{c}`" for c in md["choices"]) + "."
            default = f.default
            dtext = "−length/2" if isinstance(default, float) and math.isnan(default) else \
                _toml_value(default)
            out.append(f"| `{f.name}` | `{dtext}` | {md.get('unit', '')} | {meaning} |")
        out.append("")
        for cls2, t2 in subs:
            section(cls2, t2)

    for f in dataclasses.fields(Case):
        if f.name == "source_dir":
            continue
        cls = _LISTS.get(f.name) or f.default_factory
        section(cls, f.name)
    out += ["## Derived constants", "",
            "Derived by `parsph.config.derive` (printed by `parsph info`, written to the",
            "`[derived]` table of `OUT/run.toml`):", ""]
    for name, comment in _derived_comments().items():
        out.append(f"- `{name}`: {comment}")
    out.append("")
    return "\n".join(out)


def _derived_comments() -> dict:
    import inspect
    src = inspect.getsource(Derived)
    return {m.group(1): m.group(2).strip() for m in
            re.finditer(r"^\s+(\w+): \w+\s+# (.*)$", src, re.M)}


if __name__ == "__main__":
    print(case_reference_markdown(), end="")
