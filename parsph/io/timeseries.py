"""Diagnostics time series (``OUT/timeseries.h5``), one row per output interval.

Layout (``format = "parsph-timeseries"``, ``format_version = 1``)::

    /                 file attributes: the caller's ``attrs`` (dict values as ``k_json``
                      JSON strings), plus format, format_version and ``variables`` (the
                      variable names in creation order, an array of strings)
    /time             float64, shape (rows,), resizable (maxshape None), chunked
    /<variable>       float64, shape (rows,), resizable, chunked -- one per variable

The writer keeps the file open (with HDF5 file locking off, so other processes can read
it meanwhile).  Each :meth:`TimeseriesWriter.append` writes the variables first and ``time`` last, then
flushes, so a killed run leaves a readable file; a reader uses the shortest dataset length.
Integer diagnostics (step, n_fluid, n_lost) are stored as float64 too.
"""
from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping

import h5py
import numpy as np

from .state import (StateFileError, WriteError, _check_format, _err, _open_h5,  # noqa: F401
                    _plain, decode_attrs, encode_attrs, write_error, write_h5_atomic)

__all__ = ["FORMAT", "FORMAT_VERSION", "TimeseriesWriter", "TimeseriesDamaged", "read_timeseries"]

FORMAT = "parsph-timeseries"
FORMAT_VERSION = 1
RESERVED_ATTRS = ("format", "format_version", "variables")
CHUNK_ROWS = 1024


def _check_variables(variables: Iterable[str]) -> list[str]:
    names = list(variables)
    for name in names:
        if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
            raise ValueError(f"bad variable name {name!r}")
    if "time" in names:
        raise ValueError("'time' is implicit; do not list it among the variables")
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate variable names in {names}")
    return names


def _stored_variables(f: h5py.File, path) -> list[str]:
    v = _plain(f.attrs.get("variables", None))
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list):
        raise _err(path, "no 'variables' attribute")
    for name in ["time", *v]:
        if name not in f or not isinstance(f[name], h5py.Dataset):
            raise _err(path, f"dataset {name!r} listed but missing")
    return v


def room_for_a_row(n_variables: int) -> int:
    """Free disk space the writer requires before it appends a row: the row may allocate
    one chunk per dataset, plus HDF5's metadata (twice that, for safety)."""
    return 2 * (n_variables + 1) * CHUNK_ROWS * 8 + 64 * 1024


class TimeseriesDamaged(StateFileError):
    """The time series cannot be continued at the row a restart needs (missing, damaged
    beyond salvage, or fewer rows than the checkpoint recorded)."""


def _create(path, names, file_attrs, rows=None) -> None:
    """Write a time series file atomically: empty, or holding `rows` ({name: array})."""
    def build(f):
        for key, value in file_attrs.items():
            f.attrs[key] = value
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = np.int64(FORMAT_VERSION)
        f.attrs["variables"] = np.array(names, dtype=h5py.string_dtype())
        for name in ["time", *names]:
            data = np.zeros(0) if rows is None else np.asarray(rows[name], np.float64)
            f.create_dataset(name, data=data, maxshape=(None,), chunks=(CHUNK_ROWS,))

    write_h5_atomic(path, build)


def _salvage(path, names, k):
    """The first k rows of every variable of a damaged file, read-only ({name: array}),
    or a TimeseriesDamaged saying why they cannot be had."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            rows = {}
            for name in ["time", *names]:
                if name not in f:
                    raise TimeseriesDamaged(f"{path}: no dataset {name!r}")
                if f[name].shape[0] < k:
                    raise TimeseriesDamaged(f"{path}: has only {f[name].shape[0]} rows of "
                                            f"{name!r}, the checkpoint needs {k}")
                rows[name] = np.asarray(f[name][:k], dtype=np.float64)
    except OSError as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise TimeseriesDamaged(f"{path}: unreadable ({first})") from None
    if k > 1 and not np.all(np.diff(rows["time"]) > 0):
        raise TimeseriesDamaged(f"{path}: the first {k} times do not increase (damaged data)")
    return rows


class TimeseriesWriter:
    """Append-only writer for the diagnostics time series.

    ``TimeseriesWriter(path, variables, attrs)`` creates (or replaces) the file;
    ``TimeseriesWriter(path, variables, attrs, resume_rows=k)`` reopens an existing file,
    checks that its variable set equals ``variables``, truncates every dataset to ``k``
    rows (dropping rows written after the checkpoint being resumed) and continues;
    ``attrs`` then update the stored file attributes. A file that cannot be truncated in
    place (damaged metadata, a write cut short) is rebuilt from its first ``k`` rows when
    they can still be read; otherwise TimeseriesDamaged.

    ``time`` must increase strictly from row to row. A failed write (a full disk) raises
    WriteError; before each row the writer checks that the disk has room for the chunks
    the row may allocate, so that HDF5 is never left with a half-written file it cannot
    close.
    """

    def __init__(self, path, variables: list[str], attrs: Mapping,
                 resume_rows: int | None = None):
        self.path = os.fspath(path)
        names = _check_variables(variables)
        file_attrs = encode_attrs(attrs, reserved=RESERVED_ATTRS)
        self._file: h5py.File | None = None
        self._room_needed = room_for_a_row(len(names))
        if resume_rows is None:
            _create(self.path, names, file_attrs)
            self._open(names, 0)
            return
        k = int(resume_rows)
        if k < 0:
            raise ValueError(f"resume_rows must be >= 0 (got {resume_rows})")
        if not os.path.exists(self.path):
            raise TimeseriesDamaged(f"{self.path}: no such file")
        try:
            self._truncate_in_place(names, k, file_attrs)
        except TimeseriesDamaged:
            raise
        except (StateFileError, OSError, RuntimeError, KeyError, ValueError):
            rows = _salvage(self.path, names, k)
            _create(self.path, names, file_attrs, rows)
        self._open(names, k)

    def _truncate_in_place(self, names, k, file_attrs):
        f = _open_h5(self.path, "r+", locking=False)
        try:
            _check_format(f, self.path, FORMAT, FORMAT_VERSION, need_complete=False)
            stored = _stored_variables(f, self.path)
            if set(stored) != set(names):
                only_file = sorted(set(stored) - set(names))
                only_new = sorted(set(names) - set(stored))
                raise TimeseriesDamaged(f"{self.path}: variable set does not match the run "
                                        f"being resumed (only in file: {only_file}, only in "
                                        f"run: {only_new})")
            have = min(f[name].shape[0] for name in ["time", *stored])
            if k > have:
                raise TimeseriesDamaged(f"{self.path}: has only {have} complete rows, the "
                                        f"checkpoint needs {k}")
            for name in ["time", *stored]:
                f[name].resize((k,))
            for key, value in file_attrs.items():
                f.attrs[key] = value
        finally:
            f.close()

    def _open(self, names, k):
        try:
            self._file = h5py.File(self.path, "r+", locking=False)
        except OSError as e:
            raise write_error(self.path, e) from None
        stored = _stored_variables(self._file, self.path)
        self._variables = stored if set(stored) == set(names) else names
        self._rows = k
        self._last_time = float(self._file["time"][k - 1]) if k else -math.inf

    # ----------------------------------------------------------------------------------
    @property
    def rows(self) -> int:
        """Number of rows written so far (including the resumed ones)."""
        return self._rows

    @property
    def variables(self) -> list[str]:
        return list(self._variables)

    def append(self, time: float, values: Mapping[str, float]) -> None:
        """Write one row.  ``values`` must have exactly the writer's variables as keys."""
        if self._file is None:
            raise ValueError(f"{self.path}: writer is closed")
        missing = [name for name in self._variables if name not in values]
        if missing:
            raise KeyError(f"timeseries row is missing variable(s) {', '.join(missing)}")
        extra = sorted(set(values) - set(self._variables))
        if extra:
            raise KeyError(f"timeseries row has unknown variable(s) {', '.join(map(str, extra))}")
        t = float(time)
        if not t > self._last_time:  # also rejects NaN
            raise ValueError(f"time {t!r} does not increase (previous row has {self._last_time!r})")
        row = {name: float(values[name]) for name in self._variables}
        n = self._rows + 1
        f = self._file
        self._check_room()
        try:
            for name in self._variables:
                ds = f[name]
                ds.resize((n,))
                ds[n - 1] = row[name]
            ds = f["time"]
            ds.resize((n,))
            ds[n - 1] = t
            f.flush()
        except (OSError, RuntimeError) as e:
            raise write_error(self.path, e) from None
        self._rows = n
        self._last_time = t

    def _check_room(self):
        try:
            st = os.statvfs(os.path.dirname(self.path) or ".")
        except OSError:
            return
        free = st.f_bavail * st.f_frsize
        if free < self._room_needed:
            raise WriteError(f"cannot write {self.path}: No space left on device "
                             f"({free} bytes free, a row may need {self._room_needed})")

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            try:
                self._file.flush()
            finally:
                self._file.close()
                self._file = None

    def __enter__(self) -> "TimeseriesWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _read_timeseries(path, decode_json: bool) -> tuple[dict[str, np.ndarray], dict]:
    # The writer and readers open with locking=False so that a monitoring process (or the
    # solver itself) can read the file while the run holds it open for appending.
    with _open_h5(path, "r", locking=False) as f:
        _check_format(f, path, FORMAT, FORMAT_VERSION, need_complete=False)
        names = ["time", *_stored_variables(f, path)]
        n = min(f[name].shape[0] for name in names)
        data = {name: np.asarray(f[name][:n], dtype=np.float64) for name in names}
        attrs = decode_attrs(f.attrs, skip=RESERVED_ATTRS, decode_json=decode_json, path=path)
    return data, attrs


def read_timeseries(path) -> tuple[dict[str, np.ndarray], dict]:
    """Read a time series: ``({"time": ..., var: ...}, attrs)`` (float64 arrays, all the
    same length; ``k_json`` attributes decoded to dicts under ``k``)."""
    return _read_timeseries(path, decode_json=True)
