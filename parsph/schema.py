"""The case-file schema: every key of a case file, its type, default, unit and meaning, as
frozen dataclasses (one a TOML section; a field's metadata documents the key), with the
limits a key is checked against. The single source of truth for the keys: the loader
(parsph.config), the `--set` overrides, `parsph info` and docs/case-file.md
(parsph.casedoc) are all made from it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field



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


LIST_SECTIONS = {"probes": ProbeSection, "gauges": GaugeSection, "obstacles": ObstacleSection}


def tank_bottom(case: Case) -> float:
    """Tank-frame z of the tank's floor (its lowest interior point) [m]."""
    tk = case.tank
    return 0.0 if tk.shape in ("rectangular", "box") else tk.centre[1] - tk.radius


def case_dim(case: Case) -> int:
    """The dimension of the case: 3 for the 'box' and 'cylinder' tanks, 2 otherwise."""
    return 3 if case.tank.shape in ("box", "cylinder") else 2


TABLE_KEYS = ("roll_table", "rotation_x_table", "rotation_z_table")
