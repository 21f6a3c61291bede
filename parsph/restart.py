"""What a restart needs besides the particle rows: stop requests (signals, wall budget),
the choice of checkpoint, and the rule for which case keys may change.

A checkpoint is written at the end of a step, after that step's outputs and before any
end-of-run extras (final row, final snapshot), so a run continued from it writes exactly
the rows and snapshots the uninterrupted run would have written.
"""
from __future__ import annotations

import tomllib

from .config import apply_overrides, case_from_dict, case_to_dict
from .schema import Case, CaseError
from .io.checkpoint import list_checkpoints, read_checkpoint
from .io.state import StateFileError
from .status import no_checkpoint_reason
from .stopsignals import (STOP_NAMES, STOP_NONE, STOP_SIGTERM, STOP_SIGUSR1,  # noqa: F401
                          STOP_WALL_BUDGET, StopSignals)

#: Case keys a restart may change: what and when to write, when to stop, and how the
#: ranks share the work.
RESTARTABLE_SECTIONS = ("output", "checkpoint", "parallel")
RESTARTABLE_KEYS = ("time.t_end", "time.max_steps", "time.wall_budget", "case.description",
                    "limits.check_memory")


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _restartable(key):
    return key in RESTARTABLE_KEYS or key.split(".")[0] in RESTARTABLE_SECTIONS


def check_restart_changes(old: Case, new: Case):
    """CaseError naming the first key that a restart may not change but does."""
    a, b = _flatten(case_to_dict(old)), _flatten(case_to_dict(new))
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key) and not _restartable(key):
            raise CaseError(f"{key}: cannot change on restart (checkpoint has "
                            f"{a.get(key)!r}, now {b.get(key)!r}); only time.t_end, "
                            f"time.max_steps, time.wall_budget, limits.check_memory and "
                            f"the [output], [checkpoint] and [parallel] keys may")


def case_from_checkpoint(attrs, overrides, source_dir) -> tuple[Case, Case]:
    """(the case stored in the checkpoint, that case with `overrides` applied)."""
    raw = tomllib.loads(attrs["case_toml"])
    old = case_from_dict(raw, source_dir)
    new = case_from_dict(apply_overrides(raw, overrides), source_dir)
    check_restart_changes(old, new)
    return old, new


def newest_valid_checkpoint(out_dir, domain, warn):
    """(path, local rows, attrs) of the newest checkpoint that reads back intact; damaged
    or incomplete ones are skipped with `warn(message)`. StateFileError if none."""
    found = list_checkpoints(out_dir)
    if not found:
        raise StateFileError(f"{out_dir}: {no_checkpoint_reason(out_dir)}")
    for _, path in found:
        try:
            fields, attrs = read_checkpoint(path, domain)
        except StateFileError as e:
            warn(f"warning: skipping checkpoint {path}: {e}")
            continue
        return path, fields, attrs
    raise StateFileError(f"{out_dir}: none of the {len(found)} checkpoints is readable")
