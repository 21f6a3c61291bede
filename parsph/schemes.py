"""Which schemes a case switches on, and their label in the paper's naming."""
from __future__ import annotations

from .config import Case


def scheme_label(case: Case) -> str:
    """'δR-SPH' plus the enhancements in the paper's order, e.g. δR-SPH-VEM+-HPDC-VCS-OPS."""
    s = case.scheme
    parts = ["δR-SPH"]
    if s.divergence == "vem":
        parts.append("VEM")
    elif s.divergence == "vem+":
        parts.append("VEM+")
    if s.hpdc:
        parts.append("HPDC")
    if s.vcs:
        parts.append("VCS")
    if s.shifting == "ops":
        parts.append("OPS")
    return "-".join(parts)
