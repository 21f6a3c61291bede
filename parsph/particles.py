"""ParticleSet: the structure-of-arrays of one rank's particles, owned and halo copies together
in one (cell, gid) order (the Domain marks the owned ones).

Two kinds of field: *state* fields are the particle state that checkpoints and final.h5
hold (everything the next step reads); *work* fields are recomputed every step. Both are
permuted together when the particles are re-sorted or compacted.
"""
from __future__ import annotations

import numpy as np

# name: (dtype, trailing shape)
STATE_FIELDS = {
    "gid": (np.int64, ()),
    "kind": (np.int8, ()),          # kernels.FLUID / WALL / LOST
    "pos": (np.float64, (2,)),      # world frame [m]
    "vel": (np.float64, (2,)),      # [m/s]
    "rho": (np.float64, ()),        # [kg/m^3]
    "mass": (np.float64, ()),       # [kg/m]
    "psi": (np.float64, ()),        # HPDC divergence-cleaning scalar [m^2/s^2]
    "pos_ref": (np.float64, (2,)),  # tank-frame reference position (walls: x_w(0))
    "normal_ref": (np.float64, (2,)),  # tank-frame wall normal into the liquid (walls)
    "p_vcs": (np.float64, ()),      # VCS pressure, persistent Jacobi iterate [Pa]
    "p_vem2": (np.float64, ()),     # VEM+ secondary pressure p_VEM-II, persistent [Pa]
    "pos_sorted": (np.float64, (2,)),  # positions at the last sort: the neighbour list and
                                       # the particle order were built from them [m]
}

# Between steps only the state and the wall placement carry over to the next step.
BETWEEN_STEPS = frozenset(STATE_FIELDS) | {"normal", "wall_acc"}

WORK_FIELDS = {
    "press": (np.float64, ()),
    "normal": (np.float64, (2,)),   # walls: rotated normal_ref; fluid: -grad C / |grad C|
    "wall_acc": (np.float64, (2,)),
    "cat": (np.int8, ()),
    "cat_tmp": (np.int8, ()),
    "corr": (np.float64, (4,)),
    "conc": (np.float64, ()),
    "posdiv": (np.float64, ()),
    "n_fluid_nb": (np.int64, ()),
    "wall_dist": (np.float64, ()),
    "kernel_sum": (np.float64, ()),
    "divu": (np.float64, ()),
    "acc": (np.float64, (2,)),
    "drho": (np.float64, ()),
    "dpsi": (np.float64, ()),
    "viscdt": (np.float64, ()),
    "ops_dt": (np.float64, ()),
    "cell_x": (np.int64, ()),
    "cell_z": (np.int64, ()),
    "pos_n": (np.float64, (2,)),       # state at t^n, for the corrector
    "vel_n": (np.float64, (2,)),
    "rho_n": (np.float64, ()),
    "psi_n": (np.float64, ()),
    "divu_fluid": (np.float64, ()),    # <div u> over fluid neighbours (VEM)
    "p_vem": (np.float64, ()),         # p_VEM-I [Pa]
    "p_corr": (np.float64, ()),        # pressure whose acceleration is a_VEM [Pa]
    "acc_vem": (np.float64, (2,)),     # a_VEM of the corrective pressure p_corr
    "acc_vem2": (np.float64, (2,)),    # a_II = -G p_VEM-II / rho of the nested VEM+ [m/s^2]
    "ppe_new": (np.float64, ()),       # new p_VCS before the vicinity condition
    "ppe_new2": (np.float64, ()),      # new p_VEM-II before the vicinity condition
    "shift": (np.float64, (2,)),       # dr_VCS + dr_OPS of the corrector [m]
    "shift_ops": (np.float64, (2,)),
}


class ParticleSet:
    def __init__(self, **state):
        n = len(state["gid"])
        for name in ("p_vcs", "p_vem2"):
            state.setdefault(name, np.zeros(n))
        state.setdefault("pos_sorted", np.array(state["pos"], dtype=np.float64))
        missing = set(STATE_FIELDS) - set(state)
        if missing:
            raise ValueError(f"missing particle fields: {sorted(missing)}")
        n = len(state["gid"])
        self.arrays = {}
        for name, (dtype, shape) in STATE_FIELDS.items():
            a = np.ascontiguousarray(state[name], dtype=dtype)
            if a.shape != (n,) + shape:
                raise ValueError(f"particle field {name}: shape {a.shape}, expected {(n,) + shape}")
            self.arrays[name] = a
        for name, (dtype, shape) in WORK_FIELDS.items():
            self.arrays[name] = np.zeros((n,) + shape, dtype=dtype)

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
