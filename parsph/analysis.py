"""Loading a run's output directory for analysis."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

from .io.fields import FIELDS_DIR, read_index
from .io.state import StateFileError
from .io.timeseries import _read_timeseries

__all__ = ["open_run", "open_fields", "INTEGER_VARIABLES"]

#: Diagnostics stored as float64 in timeseries.h5 but integer-valued.
INTEGER_VARIABLES = ("step", "n_fluid", "n_lost")


def _check_dir(out_dir) -> str:
    d = os.fspath(out_dir)
    if not os.path.isdir(d):
        raise StateFileError(f"{d}: no such output directory")
    return d


def open_run(out_dir) -> xr.Dataset:
    """The diagnostics of ``out_dir/timeseries.h5`` as an :class:`xarray.Dataset`.

    Coordinate ``time``; one data variable per stored variable (float64, except ``step``,
    ``n_fluid``, ``n_lost``, which are int64 unless they contain non-finite values).  The
    file attributes become ``ds.attrs``; dict-valued ones stay JSON strings under their
    ``<key>_json`` name so the Dataset remains netCDF-compatible.
    """
    d = _check_dir(out_dir)
    data, attrs = _read_timeseries(os.path.join(d, "timeseries.h5"), decode_json=False)
    time = data.pop("time")
    variables = {}
    for name, values in data.items():
        if name in INTEGER_VARIABLES and np.all(np.isfinite(values)):
            values = np.rint(values).astype(np.int64)
        variables[name] = ("time", values)
    return xr.Dataset(variables, coords={"time": ("time", time)}, attrs=attrs)


def open_fields(out_dir) -> list[tuple[float, Path]]:
    """``[(time, path_to_h5), ...]`` of the field snapshots listed in
    ``out_dir/fields/index.json``, sorted by time."""
    d = _check_dir(out_dir)
    entries = read_index(d)
    base = Path(d) / FIELDS_DIR
    return sorted(((e["time"], base / e["file"]) for e in entries), key=lambda x: x[0])
