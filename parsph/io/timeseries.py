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

from .state import (StateFileError, _check_format, _err, _open_h5, _plain,  # noqa: F401
                    atomic_path, decode_attrs, encode_attrs)

__all__ = ["FORMAT", "FORMAT_VERSION", "TimeseriesWriter", "read_timeseries"]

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


class TimeseriesWriter:
    """Append-only writer for the diagnostics time series.

    ``TimeseriesWriter(path, variables, attrs)`` creates (or replaces) the file;
    ``TimeseriesWriter(path, variables, attrs, resume_rows=k)`` reopens an existing file,
    checks that its variable set equals ``variables``, truncates every dataset to ``k``
    rows (dropping rows written after the checkpoint being resumed) and continues;
    ``attrs`` then update the stored file attributes.

    ``time`` must increase strictly from row to row.
    """

    def __init__(self, path, variables: list[str], attrs: Mapping,
                 resume_rows: int | None = None):
        self.path = os.fspath(path)
        names = _check_variables(variables)
        file_attrs = encode_attrs(attrs, reserved=RESERVED_ATTRS)
        self._file: h5py.File | None = None
        if resume_rows is None:
            # Create the empty structure atomically, then reopen it for appending.
            with atomic_path(self.path) as tmp:
                with h5py.File(tmp, "w") as f:
                    for key, value in file_attrs.items():
                        f.attrs[key] = value
                    f.attrs["format"] = FORMAT
                    f.attrs["format_version"] = np.int64(FORMAT_VERSION)
                    f.attrs["variables"] = np.array(names, dtype=h5py.string_dtype())
                    for name in ["time", *names]:
                        f.create_dataset(name, shape=(0,), maxshape=(None,), dtype=np.float64,
                                         chunks=(CHUNK_ROWS,))
            self._file = h5py.File(self.path, "r+", locking=False)
            self._variables = names
            self._rows = 0
            self._last_time = -math.inf
        else:
            k = int(resume_rows)
            if k < 0:
                raise ValueError(f"resume_rows must be >= 0 (got {resume_rows})")
            f = _open_h5(self.path, "r+", locking=False)
            try:
                _check_format(f, self.path, FORMAT, FORMAT_VERSION, need_complete=False)
                stored = _stored_variables(f, self.path)
                if set(stored) != set(names):
                    only_file = sorted(set(stored) - set(names))
                    only_new = sorted(set(names) - set(stored))
                    raise _err(self.path, "variable set does not match the run being resumed "
                                          f"(only in file: {only_file}, only in run: {only_new})")
                have = min(f[name].shape[0] for name in ["time", *stored])
                if k > have:
                    raise _err(self.path, f"has only {have} complete rows, cannot resume at row {k}")
                for name in ["time", *stored]:
                    f[name].resize((k,))
                for key, value in file_attrs.items():
                    f.attrs[key] = value
                f.flush()
            except BaseException:
                f.close()
                raise
            self._file = f
            self._variables = stored
            self._rows = k
            self._last_time = float(f["time"][k - 1]) if k else -math.inf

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
        for name in self._variables:
            ds = f[name]
            ds.resize((n,))
            ds[n - 1] = row[name]
        ds = f["time"]
        ds.resize((n,))
        ds[n - 1] = t
        f.flush()
        self._rows = n
        self._last_time = t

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
