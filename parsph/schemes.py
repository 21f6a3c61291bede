"""The enhancements of δR-SPH, each declared once: its label in the paper's naming, the case
keys that switch and set it, the particle fields it owns, the points of the step where it
acts, and its section of docs/theory.md. The label of a run, `parsph info` and the solver's
switches all read this table.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .schema import Case, SchemeSection


@dataclass(frozen=True)
class Scheme:
    label: str
    switched_on: Callable[[SchemeSection], bool]
    keys: tuple        # case keys that switch and set it
    fields: tuple      # particle fields it owns (parsph.particles)
    acts: tuple        # where in the step it acts (docs/theory.md §10.2)
    theory: str        # its section of docs/theory.md


SCHEMES = (
    Scheme("VEM", lambda s: s.divergence == "vem",
           ("scheme.divergence = 'vem'", "scheme.vem_threshold"),
           ("divu_fluid", "p_vem", "p_corr", "acc_vem"),
           ("start of the step: p_VEM = -rho c0^2 dt <div u>^F and its acceleration a_VEM",
            "corrector: a_VEM added, capped at vem_threshold |a|"), "§5"),
    Scheme("VEM+", lambda s: s.divergence == "vem+",
           ("scheme.divergence = 'vem+'", "scheme.vem_threshold", "scheme.vem_plus_*"),
           ("divu_fluid", "p_vem", "p_vem2", "ppe_new2", "p_corr", "acc_vem", "acc_vem2"),
           ("start of the step: p_VEM and the secondary pressure p_VEM-II of eq. 4 (one "
            "Jacobi sweep or conjugate gradients), their acceleration",
            "corrector: the acceleration added, capped at vem_threshold |a|"), "§12"),
    Scheme("HPDC", lambda s: s.hpdc, ("scheme.hpdc",), ("psi", "psi_n", "dpsi"),
           ("every stage interaction: -grad psi in the momentum equation, dpsi/dt",
            "predictor and corrector: psi advanced with rho"), "§6"),
    Scheme("VCS", lambda s: s.vcs, ("scheme.vcs",), ("p_vcs", "ppe_new", "shift"),
           ("start of the step: one Jacobi sweep of the kernel-sum-density PPE, the "
            "shift dr_VCS", "corrector: dr_VCS added to the position"), "§7"),
    Scheme("OPS", lambda s: s.shifting == "ops", ("scheme.shifting = 'ops'",),
           ("ops_dt", "shift_ops", "shift"),
           ("every stage interaction: the time scale dt_i",
            "corrector: dr_OPS from the predicted state, added to the position"), "§8.4"),
)


def active_schemes(case: Case) -> tuple:
    """The enhancements the case switches on, in the paper's order."""
    return tuple(s for s in SCHEMES if s.switched_on(case.scheme))


def scheme_label(case: Case) -> str:
    """'δR-SPH' plus the enhancements in the paper's order, e.g. δR-SPH-VEM+-HPDC-VCS-OPS."""
    return "-".join(["δR-SPH"] + [s.label for s in active_schemes(case)])
