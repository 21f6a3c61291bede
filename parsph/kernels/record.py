"""The constants every kernel reads, in one record (a named tuple numba passes by value).

Built once per run from parsph.config.Derived by the solver (`Solver.constants`); kernels
read it as `kc.h`, `kc.c0`, ... instead of taking each constant as an argument.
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
])
