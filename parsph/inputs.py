"""The files a case reads besides itself (its motion tables), and their checksums.

A run records the SHA-256 of every such file in its checkpoints and final state; a
restart computes them again and refuses to go on with a file whose content changed (the
continuation would not be the run that was started, and nothing else would say so),
unless told `--accept-changed-inputs`, which the log records.
"""
from __future__ import annotations

import hashlib

from .case_setup import ROTATIONS
from .derivation import resolve_path
from .schema import Case, CaseError


def input_files(case: Case) -> dict:
    """{case key: resolved path} of the files the case reads."""
    found = {}
    for _, table, _ in ROTATIONS:
        name = getattr(case.motion, table).file
        if name:
            found[f"motion.{table}.file"] = resolve_path(case, name)
    return found


def input_checksums(case: Case) -> dict:
    """{case key: {"path", "sha256", "bytes"}} of the files the case reads (CaseError
    naming the key of one that cannot be read)."""
    sums = {}
    for key, path in input_files(case).items():
        digest = hashlib.sha256()
        size = 0
        try:
            with open(path, "rb") as f:
                while chunk := f.read(1 << 20):
                    digest.update(chunk)
                    size += len(chunk)
        except OSError as e:
            raise CaseError(f"{key}: cannot read {path} ({e.strerror or e})") from None
        sums[key] = {"path": str(path), "sha256": digest.hexdigest(), "bytes": size}
    return sums


def changed_inputs(recorded: dict, now: dict) -> list[str]:
    """One line for each input whose checksum in `now` is not the one `recorded`."""
    lines = []
    for key in sorted(set(recorded) | set(now)):
        a, b = recorded.get(key), now.get(key)
        if a is None or b is None:
            lines.append(f"{key}: the run {'did not read' if a is None else 'read'} "
                         f"{(a or b)['path']} when it started, the restart "
                         f"{'reads it' if a is None else 'does not'}")
        elif a["sha256"] != b["sha256"]:
            lines.append(f"{key}: {b['path']} has changed since the run read it "
                         f"(sha256 {a['sha256'][:12]}..., {a['bytes']} bytes then; "
                         f"{b['sha256'][:12]}..., {b['bytes']} bytes now)")
    return lines
