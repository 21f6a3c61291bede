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
whatever share of the rows they read and one reduction.  Atomicity: the file is written as
``<name>.tmp``, fsynced and renamed; a writer killed mid-way leaves only the ``.tmp``.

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

from .state import (StateFileError, WriteError, _check_format, _fsync_dir, _fsync_path,
                    decode_attrs, encode_attrs, reserve_space, write_error)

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


# Room for HDF5's own metadata besides the data (object headers, the group's heap and
# B-tree, attributes): measured ~12 KB for 13 fields and a 5 KB case. The file keeps the
# size reserved (HDF5 does not truncate a file that is longer than its data), so the
# margin is small: +25 % on a 3,000-particle checkpoint, +0.05 % on a million particles.
METADATA_RESERVE = 64 * 1024


def checkpoint_bytes(n_total, fields, file_attrs) -> int:
    """Disk space to reserve for a checkpoint of `n_total` rows of `fields` (the size of
    the checkpoint file)."""
    row = sum(a.dtype.itemsize * int(np.prod(a.shape[1:], dtype=np.int64))
              for a in fields.values())
    attr = sum(len(str(v)) for v in file_attrs.values())
    return n_total * row + METADATA_RESERVE + 2048 * len(fields) + 2 * attr


def _unlink(*paths):
    for p in paths:
        with contextlib.suppress(OSError):
            os.unlink(p)


def write_checkpoint(path, domain, fields, attrs) -> None:
    """Write this rank's rows `fields` (owned particles) into checkpoint `path`, together
    with the other ranks. Collective: every rank calls it with the same `attrs`.

    A failed write (a full disk, above all) stops every rank alike with WriteError and
    leaves no file behind: rank 0 first reserves the whole file's space (a failure there
    touches no HDF5 file), then every phase ends with the ranks agreeing on success
    before the next collective step, so no rank waits in HDF5 for one that gave up."""
    path = os.fspath(path)
    n = len(next(iter(fields.values())))
    first = domain.row_offset(n)
    total = domain.allsum(int(n))
    # collective transfers need every rank in the call: h5py skips empty selections
    collective = domain.size > 1 and domain.allmin(int(n)) > 0
    checksums = _global_checksums(domain, fields, first)
    file_attrs = encode_attrs(attrs, reserved=RESERVED_ATTRS)
    tmp = path + ".tmp"
    reservation = tmp + ".reserve"
    need = checkpoint_bytes(total, fields, file_attrs)

    def agree(error):
        message = domain.first_error(error)
        if message is None:
            return
        with contextlib.suppress(Exception):
            if f is not None and f.id.valid:
                f.close()
        if domain.rank == 0:
            _unlink(tmp, reservation)
        raise WriteError(message)

    f = None
    error = None
    if domain.rank == 0:    # 1. the space for the whole file, before HDF5 touches it
        try:
            os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
            reserve_space(reservation, need)
        except OSError as e:
            error = str(write_error(path, e))
    agree(error)
    try:                    # 2. the file and its datasets (HDF5 metadata, in its cache)
        f = domain.open_h5(tmp, "w")
        grp = f.create_group(PARTICLES_GROUP)
        dsets = {name: grp.create_dataset(name, shape=(total,) + a.shape[1:], dtype=a.dtype)
                 for name, a in fields.items()}
    except (OSError, RuntimeError, ValueError) as e:
        error = str(write_error(path, e))
    agree(error)
    if domain.rank == 0:    # 3. hand the reserved space over to the file
        try:
            _unlink(reservation)
            reserve_space(tmp, need)
        except OSError as e:
            error = str(write_error(path, e))
    agree(error)
    try:                    # 4. the rows of every rank
        for name, a in fields.items():
            if collective:
                with dsets[name].collective:
                    dsets[name][first:first + n] = a
            elif n:
                dsets[name][first:first + n] = a
    except (OSError, RuntimeError, ValueError) as e:
        error = str(write_error(path, e))
    agree(error)
    try:                    # 5. attributes, "complete" last, close
        for key, value in file_attrs.items():
            f.attrs[key] = value
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = np.int64(FORMAT_VERSION)
        f.attrs["n_particles"] = np.int64(total)
        f.attrs["checksums_json"] = json.dumps(checksums)
        f.flush()
        f.attrs["complete"] = np.int64(1)
        f.close()
    except (OSError, RuntimeError, ValueError) as e:
        error = str(write_error(path, e))
    agree(error)
    f = None
    if domain.rank == 0:    # 6. atomically in place
        try:
            _fsync_path(tmp)
            os.replace(tmp, path)
            _fsync_dir(os.path.dirname(path))
        except OSError as e:
            error = str(write_error(path, e))
    agree(error)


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
    N / ranks rows) and the file's attributes; collective. Raises StateFileError on every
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
    with domain.open_h5(path, "r") as f:
        grp = f[PARTICLES_GROUP]
        fields = {name: grp[name][lo:hi] for name in grp}
    got = _global_checksums(domain, fields, lo)
    wrong = sorted(name for name in expected if got.get(name) != expected[name])
    if wrong or set(got) != set(expected):
        raise StateFileError(f"{path}: checksum mismatch in field(s) "
                             f"{', '.join(wrong) or 'list'} (damaged file)")
    return fields, header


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
