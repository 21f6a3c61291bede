"""Which schemes a case switches on, and their label in the paper's naming."""
from __future__ import annotations

from .config import Case


def scheme_label(case: Case) -> str:
    """'δR-SPH' plus the enhancements in the paper's order, e.g. δR-SPH-VEM+-HPDC-VCS-OPS."""
    parts = ["δR-SPH"]
    return "-".join(parts)
