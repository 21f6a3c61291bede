"""The records the kernels take instead of long lists of positional arguments (named
tuples, which numba passes by value and unpacks at compile time):

- `KernelConstants`: every constant a kernel reads, built once per run from
  parsph.derivation.Derived (`integrator.kernel_record`), read as `kc.h`, `kc.c0`, ...;
- `Particles`: the per-particle fields a pair loop reads of a particle and of its
  neighbours (`ParticleSet.view()`), read as `P.pos`, `P.rho`, ...;
- `Neighbours`: the neighbour list in CSR form (`nb.start`, `nb.index`) and the rows of
  each kind (`nb.fluid`, `nb.wall`; the walls also split by whether fluid is in reach);
- `InteractionTerms`: which optional terms a fluid-interaction kernel is compiled with;
- `Rates`: what the fluid interaction computes and the time integration consumes;
- `StepStart`: the state at t^n that the predictor and the corrector start from;
- `SurfaceFields`: the start-of-step sums of the first surface pass;
- `SchemePressures`: the pressures of VEM, VEM+ and VCS and their sweep's new values,
  `SweepSwitches` which of them a sweep computes and how;
- `RigidFrame`: the tank's rigid motion at one instant (kernels.rigid).

Inside a parallel kernel each field a loop writes is bound to a name of its own before
the loop, one per line (`conc = S.conc`): numba 0.68's parfors lose the writes into
arrays taken from a record inside the loop (`S.conc[i] = ...`), unpacked from it
(`conc, posdiv = S`) or bound several in one tuple assignment (found on surface_pass_a
and dummy_wall_pressure, whose outputs stayed 0).

Arrays are laid out like the particles: (n,) or (n, D), D = 2 (x, z) or 3 (x, y, z).
"""
from collections import namedtuple

KernelConstants = namedtuple("KernelConstants", [
    "h",           # smoothing length [m]
    "inv_h",       # 1/h [1/m]
    "w_a",         # Wendland normalisation a_D = W(0) [1/m^D]
    "f_coef",      # F(r) coefficient -5 a_D / h^2 [1/m^(D+2)]
    "support",     # 2h [m]
    "support2",    # (2h)^2 [m^2]
    "eta2",        # (0.1 h)^2 [m^2]
    "dp",          # initial spacing [m]
    "mass_fluid",  # fluid particle mass rho0 dp^D [kg (3-D), kg/m (2-D)]
    "w_dp",        # W(dp), the OPS anti-clumping reference [1/m^D]
    "c0",          # speed of sound [m/s]
    "rho0",        # reference density [kg/m^3]
    "B",           # Tait constant [Pa]
    "inv_gamma",   # 1/gamma [-]
    "series",      # binomial coefficients of (1 + x)^(1/gamma) - 1 (kernels.eos)
    "gx", "gy", "gz",   # gravity, world frame [m/s^2] (gy = 0 in 2-D)
    "beta0",       # Riemann dissipation limiter coefficient [-]
    "ddt_coef",    # delta 2h c0 [m^2/s]
    "ddt_gz",      # rho0 |g_z| / B [1/m]
    "alpha",       # artificial viscosity coefficient [-]
    "nu",          # kinematic viscosity [m^2/s]
    "hpdc_rate",   # pi c0 / (2h) [1/s]
    "shift_cap",   # largest shift of one step, h/20 [m]
    "posdiv_splash",     # free-surface detection thresholds of the dimension (§8.2)
    "posdiv_candidate_low",
    "posdiv_candidate_high",
    "rho_min", "rho_max",   # fluid particles outside [rho_min, rho_max] are removed [kg/m^3]
    "move_limit",  # largest displacement component of one step, 0.9 * 2h [m]
])

Particles = namedtuple("Particles", [
    "pos",       # (n, D) world frame [m]
    "vel",       # (n, D) [m/s]
    "rho",       # (n,) density [kg/m^3] (walls: the dummy-wall density)
    "press",     # (n,) pressure [Pa]
    "mass",      # (n,) [kg (3-D), kg/m (2-D)]
    "psi",       # (n,) HPDC scalar [m^2/s^2]
    "kind",      # (n,) int8: FLUID, WALL, LOST
    "cat",       # (n,) int8: the free-surface category (kernels.SPLASH ...)
    "normal",    # (n, D) walls: into the liquid; fluid: -grad C / |grad C|
    "wall_acc",  # (n, D) acceleration of the wall particles [m/s^2]
    "corr",      # (n, D*D) the correction matrix L = M^-1, row-major [-]
    "wall_vel_visc",  # (n, D) walls: their velocity in the laminar viscous term, the
                      # no-slip 2 u_w - (fluid average) when physics.no_slip [m/s]
])

Neighbours = namedtuple("Neighbours", [
    "start",     # (n + 1,) uint64: i's neighbours are index[start[i]:start[i + 1]]
    "index",     # uint32, in (cell, gid) order (unsigned: see kernels.space.pair)
    "fluid",     # int64 rows of the fluid particles, ascending: a prange over them gives
    "wall",      # each thread its share of the work (the rows of one kind are not spread
                 # evenly over the index range); int64 rows of the wall particles
    "wet_wall",  # int64 rows of the walls with a fluid particle in their list, and of
    "dry_wall",  # those without (the list holds every pair within 2h until the next sort)
])

InteractionTerms = namedtuple("InteractionTerms", [
    "hpdc",                  # the HPDC terms of the momentum and of dpsi/dt
    "ops_dt",                # the OPS time scale
    "artificial_viscosity",  # Monaghan's term (physics.alpha > 0)
    "laminar_viscosity",     # Morris's term (physics.nu > 0)
    "no_slip",               # wall pairs of that term take P.wall_vel_visc (physics.no_slip)
])

Rates = namedtuple("Rates", [
    "acc",       # (n, D) acceleration without gravity [m/s^2]
    "drho",      # (n,) drho/dt [kg/m^3/s]
    "dpsi",      # (n,) dpsi/dt [m^2/s^3]
    "viscdt",    # (n,) max_j u_ij.r_ij / (r^2 + eta^2), for the time step [1/s]
    "ops_dt",    # (n,) the OPS time scale of the particle [s]
])

StepStart = namedtuple("StepStart", ["pos", "vel", "rho", "psi"])

SurfaceFields = namedtuple("SurfaceFields", [
    "conc",        # (n,) kernel sum C of the volumes [-]
    "posdiv",      # (n,) position divergence <div r> [-]
    "n_fluid_nb",  # (n,) int32: fluid neighbours within 2h
    "wall_dist",   # (n,) distance to the nearest wall particle [m]
    "kernel_sum",  # (n,) sum_j m_j W_ij + m_F W(0) [kg/m^3]
    "divu",        # (n,) <div u> over fluid and wall neighbours [1/s]
])

SchemePressures = namedtuple("SchemePressures", [
    "divu_fluid",  # (n,) <div u> over fluid neighbours [1/s]
    "p_vem",       # (n,) p_VEM-I [Pa]
    "p_vcs",       # (n,) VCS pressure, persistent iterate [Pa]
    "p_vem2",      # (n,) VEM+ secondary pressure p_VEM-II, persistent iterate [Pa]
    "vcs_new",     # (n,) the sweep's new p_VCS before the vicinity condition [Pa]
    "vem2_new",    # (n,) the sweep's new p_VEM-II before the vicinity condition [Pa]
])

SweepSwitches = namedtuple("SweepSwitches", [
    "with_vcs",             # sweep p_VCS
    "with_vem2",            # sweep p_VEM-II (the one-sweep VEM+)
    "source_all",           # VEM+ source from <div u> over fluid and walls, not fluid only
    "solve_wall_vicinity",  # solve p_VEM-II on WALL_VICINITY instead of holding it at 0
    "diagonal",             # multiplier of the weakly-compressible diagonal d (1 or 0) [-]
])

RigidFrame = namedtuple("RigidFrame", [
    "pivot",       # (D,) centre of rotation, tank frame [m]
    "R",           # (D, D) rotation [-]
    "vel_matrix",  # (D, D) 3-D: R' [1/s]; 2-D: omega J, applied to R (X - p)
    "acc_matrix",  # (D, D) 3-D: R'' [1/s^2]; 2-D: alpha J - omega^2 I, applied to R (X - p)
    "shift",       # (D,) p + s [m]
    "vel_shift",   # (D,) s' [m/s]
    "acc_shift",   # (D,) s'' [m/s^2]
])
