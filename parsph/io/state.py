"""Particle state files (``OUT/final.h5``; checkpoints use the same layout).

Layout (``format = "parsph-state"``, ``format_version = 1``)::

    /                       file attributes: the caller's ``attrs`` (a dict value ``d`` under
                            key ``k`` is stored as the JSON string attribute ``k_json``), plus
                            format, format_version, n_particles and, written last, complete = 1
    /particles/<name>       one contiguous, uncompressed dataset per field, first dimension N,
                            rows sorted by ``gid`` (int64, unique); dtypes are kept

A reader treats a file without ``complete = 1`` as incomplete.  A state file is written by
all ranks together, each its slab of the gid-sorted rows (parsph.io.collective: the space
reserved first, ``<name>.tmp`` in the same directory, fsync, ``os.replace``), so it holds
the same data written on any rank count; the other files here are written atomically as
``<name>.tmp-<pid>``.

This module also holds the small helpers shared by the other writers in :mod:`parsph.io`:
:func:`atomic_path`, :func:`write_text_atomic`, :func:`encode_attrs`, :func:`decode_attrs`.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
from collections.abc import Iterable, Iterator, Mapping

import h5py
import numpy as np

from ..parallel.serial import SerialDomain

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "StateFileError",
    "WriteError",
    "describe_write_error",
    "write_error",
    "reserve_space",
    "FieldDiff",
    "write_state",
    "read_state",
    "diff_states",
    "format_diff",
    "atomic_path",
    "write_text_atomic",
    "write_bytes_atomic",
    "write_h5_atomic",
    "encode_attrs",
    "decode_attrs",
]

FORMAT = "parsph-state"
FORMAT_VERSION = 1
PARTICLES_GROUP = "particles"
#: Attributes written by :func:`write_state` itself; not accepted in ``attrs`` and not
#: returned by :func:`read_state`.
RESERVED_ATTRS = ("format", "format_version", "n_particles", "complete")
JSON_SUFFIX = "_json"


class StateFileError(ValueError):
    """A parsph output file is missing, unreadable, of the wrong format or incomplete."""


class WriteError(RuntimeError):
    """An output file could not be written (disk full, quota, I/O error): the run stops
    on every rank with this one line (exit code 4); what was written before is intact."""


_H5_ERRNO_TEXT = re.compile(r"error message = '([^']*)'")


def describe_write_error(exc: BaseException) -> str:
    """The system's reason for a failed write, e.g. 'No space left on device', from an
    OSError or from the text of an HDF5 error."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    m = _H5_ERRNO_TEXT.search(str(exc))
    if m:
        return m.group(1)
    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return first[:200]


def write_error(path, exc: BaseException) -> WriteError:
    return WriteError(f"cannot write {os.fspath(path)}: {describe_write_error(exc)}")


def reserve_space(path, nbytes: int) -> None:
    """Allocate `nbytes` of disk for the file `path` (created if missing), so that
    writes into that range cannot fail for lack of space: OSError (ENOSPC) now instead of
    a failure half-way through an HDF5 write, which leaves HDF5 unable to close the file
    (and ranks of a parallel write waiting for each other). File systems without
    fallocate get glibc's emulation, which writes a zero byte per block where the file
    holds zeros (none of its content changes)."""
    fd = os.open(os.fspath(path), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        os.posix_fallocate(fd, 0, max(int(nbytes), 1))
    finally:
        os.close(fd)


def _err(path, problem: str) -> StateFileError:
    return StateFileError(f"{os.fspath(path)}: {problem}")


# --------------------------------------------------------------------------------------
# atomic writes
# --------------------------------------------------------------------------------------
def _fsync_path(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(dirname: str) -> None:
    try:
        fd = os.open(dirname or ".", os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some filesystems refuse fsync on directories
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path) -> Iterator[str]:
    """Yield a temporary path ``<path>.tmp-<pid>`` to write; on success fsync it and
    ``os.replace`` it onto ``path``.  On any exception the temporary file is removed and
    nothing appears at ``path`` (an existing file there is left untouched).

    The caller must have closed the temporary file when the ``with`` block ends.
    """
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        yield tmp
        _fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(os.path.dirname(path))


def write_bytes_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically; WriteError (naming ``path`` and the reason,
    e.g. no space left) if it cannot be written, with nothing left behind."""
    try:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
    except OSError as e:
        raise write_error(path, e) from None


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (WriteError if it cannot be)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_h5_atomic(path, build, **file_kw) -> None:
    """Write the HDF5 file that ``build(f)`` fills in, atomically. The file is made in
    memory and written out as bytes, so a full disk is an ordinary failed write
    (WriteError, nothing left behind), never an HDF5 library that cannot close its file."""
    buffer = io.BytesIO()
    with h5py.File(buffer, "w", **file_kw) as f:
        build(f)
    write_bytes_atomic(path, buffer.getbuffer())


# --------------------------------------------------------------------------------------
# attributes
# --------------------------------------------------------------------------------------
def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _attr_value(key: str, value):
    if value is None:
        raise TypeError(f"attribute {key!r}: None cannot be stored")
    if isinstance(value, (bool, np.bool_)):
        return int(value)  # stored as 0/1 so netCDF-style readers can handle it
    if isinstance(value, (str, int, float, np.integer, np.floating)):
        return value
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, (list, tuple, np.ndarray)):
        if len(value) and all(isinstance(v, str) for v in np.asarray(value, dtype=object).ravel()):
            return np.array(value, dtype=h5py.string_dtype())
        arr = np.asarray(value)
        if arr.dtype.kind == "b":
            arr = arr.astype(np.int8)
        if arr.dtype.kind not in "iuf":
            raise TypeError(f"attribute {key!r}: cannot store array of dtype {arr.dtype}")
        return arr
    raise TypeError(f"attribute {key!r}: cannot store a value of type {type(value).__name__}")


def encode_attrs(attrs: Mapping, reserved: Iterable[str] = ()) -> dict:
    """Turn a user ``attrs`` dict into HDF5-storable attributes.

    Numbers, strings and small numeric/string arrays are stored as they are (bools as 0/1);
    a dict value under key ``k`` becomes the JSON string attribute ``k_json``.  Keys ending
    in ``_json`` are reserved for such dicts; keys in ``reserved`` are rejected.
    """
    reserved = set(reserved)
    out: dict = {}
    for key, value in attrs.items():
        if not isinstance(key, str) or not key:
            raise TypeError(f"attribute key {key!r} must be a non-empty string")
        if key in reserved:
            raise ValueError(f"attribute {key!r} is reserved (written by parsph itself)")
        if key.endswith(JSON_SUFFIX):
            raise ValueError(f"attribute key {key!r}: keys ending in {JSON_SUFFIX!r} are "
                             "reserved for dict values (pass the dict under the bare key)")
        if isinstance(value, Mapping):
            name, stored = key + JSON_SUFFIX, json.dumps(dict(value), default=_json_default)
        else:
            name, stored = key, _attr_value(key, value)
        if name in out:
            raise ValueError(f"attribute {name!r} given twice")
        out[name] = stored
    return out


def _plain(value):
    """HDF5 attribute value -> plain Python (numpy scalars to Python scalars, bytes to str)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "O" or value.dtype.kind == "S":
            return [v.decode("utf-8") if isinstance(v, bytes) else v for v in value.tolist()]
        return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def decode_attrs(h5attrs, skip: Iterable[str] = (), decode_json: bool = True, path=None) -> dict:
    """Read HDF5 attributes into a dict; ``k_json`` strings become dicts under ``k`` when
    ``decode_json`` (otherwise they are kept as strings under ``k_json``)."""
    skip = set(skip)
    out: dict = {}
    for key in h5attrs.keys():
        if key in skip:
            continue
        value = _plain(h5attrs[key])
        if decode_json and key.endswith(JSON_SUFFIX) and isinstance(value, str):
            try:
                out[key[: -len(JSON_SUFFIX)]] = json.loads(value)
            except json.JSONDecodeError as exc:
                raise _err(path or "<h5>", f"attribute {key!r} is not valid JSON ({exc})") from None
        else:
            out[key] = value
    return out


def _open_h5(path, mode: str = "r", **kw) -> h5py.File:
    """Open an HDF5 file, turning 'missing' and 'not HDF5' into StateFileError."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise _err(p, "no such file")
    if os.path.isdir(p):
        raise _err(p, "is a directory, not an HDF5 file")
    try:
        return h5py.File(p, mode, **kw)
    except OSError as exc:
        raise _err(p, f"cannot open as HDF5 ({str(exc).splitlines()[0] if str(exc) else 'unknown error'})") from None


def _check_format(f: h5py.File, path, fmt: str, version: int, need_complete: bool) -> None:
    got = _plain(f.attrs.get("format", None))
    if got != fmt:
        raise _err(path, f"not a {fmt} file (format attribute is {got!r})")
    ver = _plain(f.attrs.get("format_version", None))
    if not isinstance(ver, int) or ver < 1 or ver > version:
        raise _err(path, f"unsupported format_version {ver!r} (this reader knows 1..{version})")
    if need_complete and _plain(f.attrs.get("complete", 0)) != 1:
        raise _err(path, "incomplete file (no complete=1 attribute; writer was interrupted?)")


# --------------------------------------------------------------------------------------
# state files
# --------------------------------------------------------------------------------------
def _checked_fields(fields: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Validate this rank's rows ``fields`` (``gid`` as int64, the others as given)."""
    if "gid" not in fields:
        raise ValueError("fields must contain 'gid'")
    gid = np.asarray(fields["gid"])
    if gid.ndim != 1 or gid.dtype.kind not in "iu":
        raise ValueError(f"gid must be a 1-D integer array (got dtype {gid.dtype}, "
                         f"shape {gid.shape})")
    if gid.dtype != np.int64:
        if gid.size and (gid.max() > np.iinfo(np.int64).max):
            raise ValueError("gid values do not fit in int64")
        gid = gid.astype(np.int64)
    n = gid.shape[0]
    out = {}
    for name, arr in fields.items():
        if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
            raise ValueError(f"bad field name {name!r}")
        a = gid if name == "gid" else np.asarray(arr)
        if a.ndim == 0 or a.shape[0] != n:
            raise ValueError(f"field {name!r} has shape {a.shape}; first dimension must be N={n}")
        if a.dtype.kind not in "biufc":
            raise ValueError(f"field {name!r}: unsupported dtype {a.dtype}")
        out[name] = a
    return out


def _unique(gid: np.ndarray, domain) -> None:
    """ValueError on every rank when the gid-ordered slabs `gid` hold a gid twice (equal
    gids land on one rank, next to each other)."""
    dup = gid[1:][gid[1:] == gid[:-1]]
    n_dup = int(domain.allsum(np.array([dup.size], dtype=np.int64))[0])
    if n_dup:
        example = domain.allmin(int(dup[0]) if dup.size else np.iinfo(np.int64).max)
        raise ValueError(f"gid values are not unique ({n_dup} duplicates, e.g. {example})")


def write_state(path, fields: Mapping[str, np.ndarray], attrs: Mapping, domain=None,
                owned=None) -> None:
    """Write a particle state file atomically (layout in the module docstring).

    ``fields`` must contain ``gid`` (unique integers, stored as int64); every array has
    first dimension N.  All fields are sorted by gid.  ``attrs`` may not use the reserved
    keys ``format``, ``format_version``, ``n_particles``, ``complete``.

    ``domain``: the ranks that write the file together, each passing its arrays and the
    same ``attrs`` (collective; the rows are redistributed in gid order, so that no rank
    holds more than its share, and the file is the same whatever the rank count); None:
    this process alone.  ``owned``: the rows of ``fields`` that are this rank's (any
    numpy index, e.g. ``domain.owned(particles)``; None: all), picked field by field as
    they are sent, without a copy of them all.  A failed write is a WriteError on every
    rank, with no file left behind (parsph.io.collective).
    """
    from .collective import agreed, write_rows   # (it builds on this module's helpers)

    domain = SerialDomain(None) if domain is None else domain
    checked = agreed(domain, _checked_fields, fields)
    file_attrs = encode_attrs(attrs, reserved=RESERVED_ATTRS)
    rows, first, n = domain.in_gid_order(checked, owned)
    _unique(rows["gid"], domain)
    file_attrs.update(format=FORMAT, format_version=np.int64(FORMAT_VERSION),
                      n_particles=np.int64(n))
    # track_order: attributes list in creation order, so "complete" is visibly last
    write_rows(path, domain, rows, first, n, file_attrs, group=PARTICLES_GROUP,
               complete=True, track_order=True)


def read_state(path, fields: Iterable[str] | None = None) -> tuple[dict[str, np.ndarray], dict]:
    """Read a complete state file.

    Returns ``(arrays, attrs)``: the requested fields (all if ``fields`` is None) and the
    caller's attributes as given to :func:`write_state` (``k_json`` decoded to a dict under
    ``k``; the reserved bookkeeping attributes are not included).
    """
    with _open_h5(path) as f:
        _check_format(f, path, FORMAT, FORMAT_VERSION, need_complete=True)
        if PARTICLES_GROUP not in f or not isinstance(f[PARTICLES_GROUP], h5py.Group):
            raise _err(path, f"no /{PARTICLES_GROUP} group")
        grp = f[PARTICLES_GROUP]
        names = list(grp.keys()) if fields is None else list(fields)
        missing = [name for name in names if name not in grp]
        if missing:
            raise _err(path, f"no field(s) {', '.join(map(repr, missing))} in /{PARTICLES_GROUP}")
        arrays = {name: grp[name][()] for name in names}
        attrs = decode_attrs(f.attrs, skip=RESERVED_ATTRS, path=path)
    return arrays, attrs


def state_header(path) -> dict:
    """The caller's attributes of a complete state file, without reading its fields
    (StateFileError if it is missing, not a state file or incomplete)."""
    with _open_h5(path) as f:
        _check_format(f, path, FORMAT, FORMAT_VERSION, need_complete=True)
        return decode_attrs(f.attrs, skip=RESERVED_ATTRS, path=path)


# --------------------------------------------------------------------------------------
# comparing state files
# --------------------------------------------------------------------------------------
@dataclasses.dataclass
class FieldDiff:
    """Result of comparing one field (or attribute ``@time`` / ``@step``) of two states.

    ``n_differing`` counts particles (rows) that are not bit-identical in some component;
    ``max_abs_diff`` is the largest |a - b| in float64 over element pairs where neither
    side is NaN (NaN for non-numeric or missing fields).
    """

    name: str
    identical: bool
    max_abs_diff: float
    n_differing: int
    note: str = ""


def _per_row(a: np.ndarray) -> tuple[int, int]:
    return a.shape[0], int(np.prod(a.shape[1:], dtype=np.int64))


def _rows_as_bytes(a: np.ndarray) -> np.ndarray:
    """(N, ...) array -> (N, bytes per row) uint8 view of its raw bytes."""
    return np.ascontiguousarray(a).reshape(_per_row(a)).view(np.uint8)


def _compare_values(name: str, a: np.ndarray, b: np.ndarray, note: str = "") -> FieldDiff:
    """Compare two arrays with matching rows (first dimension)."""
    notes = [note] if note else []
    n = a.shape[0]
    if a.shape[1:] != b.shape[1:]:
        notes.append(f"shape differs: {a.shape[1:]} vs {b.shape[1:]} per particle")
        return FieldDiff(name, False, float("nan"), n, "; ".join(notes))
    if a.dtype == b.dtype:
        row_diff = np.any(_rows_as_bytes(a) != _rows_as_bytes(b), axis=1)
    else:
        notes.append(f"dtype differs: {a.dtype} vs {b.dtype}")
        row_diff = None
    if a.dtype.kind in "biuf" and b.dtype.kind in "biuf":
        fa, fb = a.astype(np.float64).reshape(_per_row(a)), b.astype(np.float64).reshape(_per_row(b))
        na, nb = np.isnan(fa), np.isnan(fb)
        both = na & nb
        one = na ^ nb
        with np.errstate(invalid="ignore", over="ignore"):
            d = np.where((fa == fb) | na | nb, 0.0, np.abs(fa - fb))
        max_abs = float(d.max()) if d.size else 0.0
        if row_diff is None:  # different dtypes: compare by value
            sign = (np.signbit(fa) != np.signbit(fb)) & ~both
            row_diff = np.any((d != 0) | one | sign, axis=1)
        n_nan = int(np.count_nonzero(one))
        if n_nan:
            notes.append(f"{n_nan} element(s) NaN on one side only")
    else:
        max_abs = float("nan")
        if row_diff is None:
            row_diff = np.ones(n, dtype=bool)
    n_diff = int(np.count_nonzero(row_diff))
    identical = n_diff == 0 and a.dtype == b.dtype
    return FieldDiff(name, identical, max_abs, n_diff, "; ".join(notes))


def _attr_diff(name: str, a, b) -> FieldDiff:
    if a is None or b is None:
        side = "A" if b is None else "B"
        return FieldDiff("@" + name, False, float("nan"), 1, f"attribute only in {side}")
    aa, bb = np.asarray(a), np.asarray(b)
    same = aa.dtype == bb.dtype and aa.shape == bb.shape and aa.tobytes() == bb.tobytes()
    try:
        with np.errstate(invalid="ignore"):
            d = float(np.max(np.abs(aa.astype(np.float64) - bb.astype(np.float64)))) if not same else 0.0
    except (TypeError, ValueError):
        d = float("nan")
    note = "" if same else f"{a!r} vs {b!r}"
    return FieldDiff("@" + name, same, d, 0 if same else 1, note)


def file_format(path) -> str:
    """The ``format`` attribute of a parsph HDF5 file ('parsph-state', 'parsph-checkpoint',
    ...); StateFileError when it is not an HDF5 file."""
    with _open_h5(path) as f:
        return str(_plain(f.attrs.get("format", "")))


def diff_states(path_a, path_b, read=read_state) -> list[FieldDiff]:
    """Compare two particle files particle by particle (matched by gid), bit for bit.

    ``read(path) -> (fields, attrs)`` reads one file (default: a state file); the rows may
    come in any order, as a checkpoint's do. Returns one :class:`FieldDiff` per dataset
    present in either file (``gid`` first, then alphabetical), then ``@time`` and ``@step``
    for those attributes present in either file.
    """
    fa, attrs_a = read(path_a)
    fb, attrs_b = read(path_b)
    ga, gb = fa["gid"], fb["gid"]
    common, ia, ib = np.intersect1d(ga, gb, assume_unique=True, return_indices=True)
    n_only_a, n_only_b = ga.size - common.size, gb.size - common.size
    gdiff = _compare_values("gid", ga[ia], gb[ib])
    if n_only_a or n_only_b:
        gdiff.identical = False
        gdiff.n_differing += n_only_a + n_only_b
        gdiff.note = (f"{n_only_a} id(s) only in A, {n_only_b} only in B; "
                      f"comparing the {common.size} common particles")
    diffs = [gdiff]
    for name in sorted((set(fa) | set(fb)) - {"gid"}):
        if name not in fa or name not in fb:
            side = "A" if name in fa else "B"
            diffs.append(FieldDiff(name, False, float("nan"), int(common.size),
                                   f"dataset only in {side}"))
            continue
        diffs.append(_compare_values(name, fa[name][ia], fb[name][ib]))
    for key in ("time", "step"):
        if key in attrs_a or key in attrs_b:
            diffs.append(_attr_diff(key, attrs_a.get(key), attrs_b.get(key)))
    return diffs


def format_diff(diffs: Iterable[FieldDiff]) -> str:
    """One line per field: ``name  identical|DIFFERENT  max|Δ|=…  n=…  note``."""
    diffs = list(diffs)
    width = max((len(d.name) for d in diffs), default=0)
    lines = []
    for d in diffs:
        status = "identical" if d.identical else "DIFFERENT"
        line = f"{d.name:<{width}}  {status:<9}  max|Δ|={d.max_abs_diff:.3e}  n={d.n_differing}"
        if d.note:
            line += f"  {d.note}"
        lines.append(line)
    return "\n".join(lines)
