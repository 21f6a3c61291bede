"""ParticleSet: the structure-of-arrays of one rank's particles, owned and halo copies together
in one (cell, gid) order (the Domain marks the owned ones).

Two kinds of field: *state* fields are the particle state that checkpoints and final.h5
hold (everything the next step reads); *work* fields are recomputed every step. Both are
permuted together when the particles are re-sorted or compacted.
"""
from __future__ import annotations

import numpy as np

from .kernels.record import (Particles, Rates, SchemePressures, StepStart, SurfaceFields)

# name: (dtype, trailing shape); "D" stands for the dimension (2 or 3), "DD" for D*D
STATE_FIELDS = {
    "gid": (np.int64, ()),
    "kind": (np.int8, ()),          # codes.FLUID / WALL / LOST
    "pos": (np.float64, ("D",)),      # world frame [m]
    "vel": (np.float64, ("D",)),      # [m/s]
    "rho": (np.float64, ()),        # [kg/m^3]
    "mass": (np.float64, ()),       # [kg] (2-D: kg/m)
    "psi": (np.float64, ()),        # HPDC divergence-cleaning scalar [m^2/s^2]
    "pos_ref": (np.float64, ("D",)),  # tank-frame reference position (walls: x_w(0))
    "normal_ref": (np.float64, ("D",)),  # tank-frame wall normal into the liquid (walls)
    "p_vcs": (np.float64, ()),      # VCS pressure, persistent Jacobi iterate [Pa]
    "p_vem2": (np.float64, ()),     # VEM+ secondary pressure p_VEM-II, persistent [Pa]
    "pos_sorted": (np.float64, ("D",)),  # positions at the last sort: the neighbour list and
                                       # the particle order were built from them [m]
}

# Between steps only the state and the wall placement carry over to the next step.
BETWEEN_STEPS = frozenset(STATE_FIELDS) | {"normal", "wall_acc"}

WORK_FIELDS = {
    "press": (np.float64, ()),
    "normal": (np.float64, ("D",)),   # walls: rotated normal_ref; fluid: -grad C / |grad C|
    "wall_acc": (np.float64, ("D",)),
    "wall_vel_visc": (np.float64, ("D",)),   # walls: velocity in the viscous term (no-slip)
    "cat": (np.int8, ()),
    "cat_tmp": (np.int8, ()),
    "corr": (np.float64, ("DD",)),   # L = M^-1, row-major
    "conc": (np.float64, ()),
    "posdiv": (np.float64, ()),
    "n_fluid_nb": (np.int32, ()),
    "wall_dist": (np.float64, ()),
    "kernel_sum": (np.float64, ()),
    "divu": (np.float64, ()),
    "acc": (np.float64, ("D",)),
    "drho": (np.float64, ()),
    "dpsi": (np.float64, ()),
    "viscdt": (np.float64, ()),
    "ops_dt": (np.float64, ()),
    "pos_n": (np.float64, ("D",)),       # state at t^n, for the corrector
    "vel_n": (np.float64, ("D",)),
    "rho_n": (np.float64, ()),
    "psi_n": (np.float64, ()),
    "divu_fluid": (np.float64, ()),    # <div u> over fluid neighbours (VEM)
    "p_vem": (np.float64, ()),         # p_VEM-I [Pa]
    "p_corr": (np.float64, ()),        # pressure whose acceleration is a_VEM [Pa]
    "acc_vem": (np.float64, ("D",)),     # a_VEM of the corrective pressure p_corr
    "acc_vem2": (np.float64, ("D",)),    # a_II = -G p_VEM-II / rho of the nested VEM+ [m/s^2]
    "ppe_new": (np.float64, ()),       # new p_VCS before the vicinity condition
    "ppe_new2": (np.float64, ()),      # new p_VEM-II before the vicinity condition
    "shift": (np.float64, ("D",)),       # dr_VCS + dr_OPS of the corrector [m]
    "shift_ops": (np.float64, ("D",)),
}


def field_shape(shape, dim):
    return tuple(dim if s == "D" else dim * dim if s == "DD" else s for s in shape)


class ParticleSet:
    """The dimension D is that of the positions given (pos of shape (n, D))."""

    def __init__(self, **state):
        n = len(state["gid"])
        dim = int(np.shape(state["pos"])[1])
        if dim not in (2, 3):
            raise ValueError(f"particle positions have {dim} components: 2 or 3")
        for name in ("p_vcs", "p_vem2"):
            state.setdefault(name, np.zeros(n))
        state.setdefault("pos_sorted", np.array(state["pos"], dtype=np.float64))
        missing = set(STATE_FIELDS) - set(state)
        if missing:
            raise ValueError(f"missing particle fields: {sorted(missing)}")
        n = len(state["gid"])
        self.__dict__["dim"] = dim
        self.arrays = {}
        for name, (dtype, shape) in STATE_FIELDS.items():
            shape = field_shape(shape, dim)
            a = np.ascontiguousarray(state[name], dtype=dtype)
            if a.shape != (n,) + shape:
                raise ValueError(f"particle field {name}: shape {a.shape}, expected {(n,) + shape}")
            self.arrays[name] = a
        for name, (dtype, shape) in WORK_FIELDS.items():
            self.arrays[name] = np.zeros((n,) + field_shape(shape, dim), dtype=dtype)

    def __getattr__(self, name):
        try:
            return self.__dict__["arrays"][name]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):
        # `p.shift += x` rebinds the attribute: keep it pointing into `arrays`, or a
        # later take() would leave a stale array of the old length behind
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            if np.shape(value) != arrays[name].shape:
                raise ValueError(f"particle field {name}: cannot assign shape "
                                 f"{np.shape(value)} to {arrays[name].shape}")
            arrays[name][...] = value
        else:
            object.__setattr__(self, name, value)

    @property
    def n(self):
        return len(self.arrays["gid"])

    def take(self, index, carry=None):
        """Reorder and/or subset the particles (index: permutation or integer selection).
        `carry` names the fields whose values must survive (default: all); the others are
        left with undefined contents of the new length, to be recomputed."""
        n_new = len(index)
        for name, a in self.arrays.items():
            if carry is None or name in carry:
                self.arrays[name] = np.ascontiguousarray(a[index])
            elif len(a) != n_new:
                self.arrays[name] = np.empty((n_new,) + a.shape[1:], dtype=a.dtype)

    def state(self):
        return {name: self.arrays[name] for name in STATE_FIELDS}

    # ---- the records the kernels take (parsph.kernels.record) -------------------------

    def view(self, **replace):
        """The fields a pair loop reads, as a kernels.record.Particles; `replace` swaps
        one for another array laid out like the particles (e.g. a stage's rho)."""
        return _record(Particles, self.arrays, replace)

    def rates(self):
        return _record(Rates, self.arrays, {})

    def step_start(self):
        return StepStart(self.pos_n, self.vel_n, self.rho_n, self.psi_n)

    def surface_fields(self):
        return _record(SurfaceFields, self.arrays, {})

    def scheme_pressures(self):
        a = self.arrays
        return SchemePressures(a["divu_fluid"], a["p_vem"], a["p_vcs"], a["p_vem2"],
                               a["ppe_new"], a["ppe_new2"])


def _record(kind, arrays, replace):
    unknown = set(replace) - set(kind._fields)
    if unknown:
        raise ValueError(f"{kind.__name__} has no field {sorted(unknown)}")
    return kind(*(replace[name] if name in replace else arrays[name]
                  for name in kind._fields))
