"""Checkpoints (``OUT/checkpoints/ckpt_<step>.h5``): written by all ranks together, read
back on any rank count.

Layout (``format = "parsph-checkpoint"``, ``format_version = 1``)::

    /                   attributes: the caller's ``attrs`` (dict values as ``k_json``), plus
                        format, format_version, n_particles, checksums_json and, written
                        last, complete = 1
    /particles/<name>   one dataset per particle field, first dimension N; rank r of the
                        writer wrote rows [offset_r, offset_r + n_r) (rank order, so the
                        row order depends on the writer's rank count; readers do not care)

Integrity: ``checksums`` holds, per field, a 64-bit sum over all 8-byte words of the
field of ``mix(word xor index)``; a sum is additive over rows, so readers verify it with
whatever share of the rows they read and one reduction.  The file is written by
parsph.io.collective (the writer of the final state and the field snapshots too): space
reserved first, ``<name>.tmp`` fsynced and renamed; a writer killed mid-way leaves only the
``.tmp``.

The collective parts go through the Domain (``open_h5``, ``row_offset``, reductions), so
this module does not know whether it runs on one rank or many.
"""
from __future__ import annotations

import contextlib
import json
import os
import re

import h5py
import numba
import numpy as np

from .collective import write_rows
from .state import StateFileError, _check_format, decode_attrs, encode_attrs

__all__ = ["FORMAT", "CHECKPOINT_DIR", "checkpoint_name", "list_checkpoints",
           "write_checkpoint", "read_checkpoint", "checkpoint_header", "prune_checkpoints",
           "field_checksum", "StateFileError"]

FORMAT = "parsph-checkpoint"
FORMAT_VERSION = 1
CHECKPOINT_DIR = "checkpoints"
PARTICLES_GROUP = "particles"
RESERVED_ATTRS = ("format", "format_version", "n_particles", "checksums", "complete")
_NAME_RE = re.compile(r"^ckpt_(\d{9})\.h5$")


def checkpoint_name(step: int) -> str:
    return f"ckpt_{int(step):09d}.h5"


def list_checkpoints(out_dir):
    """[(step, path)] of the finished checkpoint files of a run, newest first."""
    d = os.path.join(os.fspath(out_dir), CHECKPOINT_DIR)
    if not os.path.isdir(d):
        return []
    found = [(int(m.group(1)), os.path.join(d, f)) for f in os.listdir(d)
             if (m := _NAME_RE.match(f))]
    return sorted(found, reverse=True)


def _words(a: np.ndarray) -> np.ndarray:
    """The rows of `a` as 8-byte words, shape (rows, words per row)."""
    a = np.ascontiguousarray(a)
    if len(a) == 0:
        return np.zeros((0, 1), dtype=np.uint64)
    if a.dtype.itemsize < 8:
        a = a.astype(np.int64)
    return a.reshape(len(a), -1).view(np.uint64)


@numba.njit(cache=True)
def _mix_sum(words, first_word):
    """sum over k of splitmix64(words[k] xor golden * (first_word + k)) mod 2^64."""
    total = np.uint64(0)
    golden = np.uint64(0x9E3779B97F4A7C15)
    for k in range(words.size):
        z = words[k] ^ (golden * np.uint64(first_word + k))
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        total += z ^ (z >> np.uint64(31))
    return total


def field_checksum(a: np.ndarray, first_row: int) -> int:
    """The checksum contribution of rows [first_row, first_row + len(a)) of a field:
    the splitmix64 finaliser of (word xor golden * global word index), summed mod 2^64,
    so that contributions of any split of the rows add up to the whole."""
    w = _words(a)
    per_row = w.shape[1] if len(a) else 1
    return int(_mix_sum(w.ravel(), first_row * per_row))


def _global_checksums(domain, fields, first_row):
    names = sorted(fields)
    local = np.array([field_checksum(fields[n], first_row) for n in names], dtype=np.uint64)
    return {n: f"{int(v):016x}" for n, v in zip(names, domain.allsum(local))}


def write_checkpoint(path, domain, fields, attrs) -> None:
    """Write this rank's rows `fields` (owned particles, in any order) into checkpoint
    `path`, together with the other ranks, in rank order. Collective: every rank calls it
    with the same `attrs`. A failed write stops every rank alike with WriteError and leaves
    no file behind (parsph.io.collective)."""
    n = len(next(iter(fields.values())))
    first = domain.row_offset(n)
    total = domain.allsum(int(n))
    file_attrs = encode_attrs(attrs, reserved=RESERVED_ATTRS)
    file_attrs.update(format=FORMAT, format_version=np.int64(FORMAT_VERSION),
                      n_particles=np.int64(total),
                      checksums_json=json.dumps(_global_checksums(domain, fields, first)))
    write_rows(path, domain, fields, first, total, file_attrs, group=PARTICLES_GROUP,
               complete=True)


def checkpoint_header(path):
    """Rank 0's quick look: the attributes of a finished checkpoint, or StateFileError."""
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "unknown error"
        raise StateFileError(f"{path}: cannot open as HDF5 ({first})") from None
    with f:
        _check_format(f, path, FORMAT, FORMAT_VERSION, need_complete=True)
        if PARTICLES_GROUP not in f:
            raise StateFileError(f"{path}: no /{PARTICLES_GROUP} group")
        n = int(f.attrs["n_particles"])
        shapes = {name: d.shape for name, d in f[PARTICLES_GROUP].items()}
        bad = [name for name, s in shapes.items() if s[0] != n]
        if bad:
            raise StateFileError(f"{path}: field {bad[0]} has {shapes[bad[0]][0]} rows, "
                                 f"expected {n}")
        attrs = decode_attrs(f.attrs, skip=("format", "format_version", "complete"), path=path)
    return attrs


def read_checkpoint(path, domain):
    """This rank's share of the rows of checkpoint `path` (a contiguous block of about
    N / ranks rows, read by collective MPI-IO) and the file's attributes; collective. Raises StateFileError on every
    rank alike when the file is damaged, incomplete or fails its checksums."""
    path = os.fspath(path)
    header = None
    if domain.rank == 0:
        try:
            header = checkpoint_header(path)
        except StateFileError as e:
            header = e
    header = domain.bcast(header)
    if isinstance(header, StateFileError):
        raise header
    n_total = int(header.pop("n_particles"))
    expected = header.pop("checksums")
    lo = n_total * domain.rank // domain.size
    hi = n_total * (domain.rank + 1) // domain.size
    # collective transfers need every rank in the call: h5py skips empty selections
    collective = domain.size > 1 and n_total >= domain.size
    with domain.open_h5(path, "r") as f:
        grp = f[PARTICLES_GROUP]
        fields = {name: _read_rows(grp[name], lo, hi, collective) for name in grp}
    got = _global_checksums(domain, fields, lo)
    wrong = sorted(name for name in expected if got.get(name) != expected[name])
    if wrong or set(got) != set(expected):
        raise StateFileError(f"{path}: checksum mismatch in field(s) "
                             f"{', '.join(wrong) or 'list'} (damaged file)")
    return fields, header


def _read_rows(dset, lo, hi, collective):
    """Rows lo .. hi - 1 of `dset`, by one MPI-IO read of all ranks when `collective` (the
    file system then sees a few large requests, not one per rank)."""
    if not collective:
        return dset[lo:hi]
    with dset.collective:
        return dset[lo:hi]


def prune_checkpoints(out_dir, keep: int) -> list[str]:
    """Delete all but the newest `keep` checkpoints (and stale .tmp files); rank 0 only."""
    removed = []
    d = os.path.join(os.fspath(out_dir), CHECKPOINT_DIR)
    if not os.path.isdir(d):
        return removed
    stale = [os.path.join(d, f) for f in os.listdir(d)
             if f.endswith(".h5.tmp") or f.endswith(".h5.tmp.reserve")]
    for path in [p for _, p in list_checkpoints(out_dir)[keep:]] + stale:
        with contextlib.suppress(OSError):
            os.unlink(path)
            removed.append(path)
    return removed
