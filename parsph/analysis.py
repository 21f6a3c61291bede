"""Loading a run's output directory for analysis."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

import h5py
from xarray.backends import BackendArray
from xarray.core import indexing

from .analytic import spin_up_angular_momentum, spin_up_velocity
from .io.checkpoint import checkpoint_header, list_checkpoints
from .io.fields import FIELDS_DIR, read_index
from .io.state import StateFileError
from .codes import FLUID
from .io.timeseries import _read_timeseries

__all__ = ["open_run", "open_fields", "open_checkpoints", "impact_peaks", "drift",
           "window_stats", "nearest_neighbour_distance", "sample_rows", "ringing",
           "read_pressure_csv", "checkpoint_diagnostics", "SPHERIC10_IMPACTS",
           "INTEGER_VARIABLES", "rotation_about", "impulse", "SPHERIC10_FIRST_PEAK_SCATTER",
           "IMPULSE_LEAD", "IMPULSE_WINDOWS", "spin_up_against_analytic", "covers",
           "number", "NOT_REACHED"]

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


class _CheckpointField(BackendArray):
    """One particle field over a run's checkpoints, shape (time, gid, ...), read on access
    (one HDF5 read per checkpoint touched); rows are put in gid order, and particles
    missing from a checkpoint (removed earlier) read as NaN (-1 for integer fields)."""

    def __init__(self, paths, rows_of_gid, name, dtype, trailing):
        self.paths, self.rows_of_gid, self.name = paths, rows_of_gid, name
        n_gid = len(rows_of_gid[0]) if rows_of_gid else 0
        self.dtype = np.dtype(np.float64 if dtype.kind == "f" else np.int64)
        self.shape = (len(paths), n_gid) + tuple(trailing)

    def __getitem__(self, key):
        return indexing.explicit_indexing_adapter(key, self.shape,
                                                  indexing.IndexingSupport.BASIC, self._read)

    def _read(self, key):
        times = range(*key[0].indices(self.shape[0])) if isinstance(key[0], slice) \
            else [key[0]]
        out = []
        for t in times:
            with h5py.File(self.paths[t], "r") as f:
                stored = f["particles"][self.name][()]
            rows = self.rows_of_gid[t]
            full = np.full((len(rows),) + stored.shape[1:],
                           np.nan if self.dtype.kind == "f" else -1, dtype=self.dtype)
            have = rows >= 0
            full[have] = stored[rows[have]]
            out.append(full[key[1:]] if len(key) > 1 else full)
        arr = np.stack(out)
        return arr if isinstance(key[0], slice) else arr[0]


def open_checkpoints(out_dir) -> xr.Dataset:
    """A run's checkpoints as one :class:`xarray.Dataset`: coordinates ``time`` (one per
    intact checkpoint, oldest first), ``gid`` (every particle of the oldest checkpoint) and
    ``xz``; one lazily read variable per particle field, dims (time, gid[, xz]); ``step``
    along time. Damaged checkpoints are left out."""
    d = _check_dir(out_dir)
    entries = []
    for _, path in reversed(list_checkpoints(d)):
        try:
            entries.append((path, checkpoint_header(path)))
        except StateFileError:
            continue
    if not entries:
        raise StateFileError(f"{d}: no intact checkpoints")
    gids, layout = [], {}
    for path, _ in entries:
        with h5py.File(path, "r") as f:
            gids.append(f["particles"]["gid"][()])
            if not layout:
                layout = {name: (ds.dtype, ds.shape[1:]) for name, ds in f["particles"].items()}
    gid = np.sort(gids[0])
    rows_of_gid = []
    for g in gids:
        order = np.argsort(g)
        pos = np.searchsorted(g[order], gid)
        pos = np.minimum(pos, len(g) - 1)
        found = g[order][pos] == gid
        rows_of_gid.append(np.where(found, order[pos], -1))
    paths = [p for p, _ in entries]
    variables = {}
    for name, (dtype, trailing) in layout.items():
        if name == "gid":
            continue
        dims = ("time", "gid") + (("xz",) if trailing == (2,) else
                                  tuple(f"{name}_{k}" for k in range(len(trailing))))
        lazy = indexing.LazilyIndexedArray(_CheckpointField(paths, rows_of_gid, name,
                                                            dtype, trailing))
        variables[name] = xr.Variable(dims, lazy)
    time = np.array([a["time"] for _, a in entries])
    step = np.array([a["step"] for _, a in entries], dtype=np.int64)
    coords = {"time": ("time", time), "gid": ("gid", gid), "step": ("time", step)}
    if any(v.dims[-1] == "xz" for v in variables.values()):
        coords["xz"] = ("xz", ["x", "z"])
    return xr.Dataset(variables, coords=coords, attrs={"run": d, "label": entries[-1][1].get("label", "")})


# ---- quantities the paper's figures compare -------------------------------------------

#: SPHERIC Test 10, Sensor 1: impact times [s] and peak pressures [Pa] of the
#: representative experimental run (docs/benchmarks.md §1).
SPHERIC10_IMPACTS = ((2.375, 3680.0), (4.067, 3890.0), (5.672, 2660.0), (7.303, 7150.0))


def read_pressure_csv(path):
    """(t [s], p [Pa]) of a two-column CSV with '#' comment lines (the experiment file)."""
    data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    if data.shape[1] < 2:
        raise StateFileError(f"{path}: expected two columns t, p")
    return data[:, 0], data[:, 1]


#: an impact's peak is sought within this many seconds of the experiment's peak time
IMPACT_HALF_WINDOW = 0.25


def covers(time, start, end):
    """Whether a record's sample times span [start, end] to within one mean sampling
    interval. A window that a record still on its way leaves partly unsampled is not
    measured: a partial impulse or ringing would look like a finished one."""
    time = np.asarray(time, dtype=float)
    if time.size < 2:
        return False
    step = (time[-1] - time[0]) / (time.size - 1)
    return bool(time[0] <= start + step and time[-1] >= end - step)


#: what a table shows for an impact that a run still on its way has not reached
NOT_REACHED = "(not reached)"


def number(x, spec, missing=""):
    """`x` formatted by `spec` for a table cell, or `missing` where it is NaN (a window the
    record does not cover, a dry probe), so that no cell reads 'nan'."""
    return missing if np.isnan(x) else format(x, spec)


def impact_peaks(time, pressure, around, half_window=IMPACT_HALF_WINDOW):
    """[(t_peak, p_peak)] : the largest finite pressure within ±half_window of each time in
    `around` ((nan, nan) where the record does not cover the window (`covers`) or the window
    holds no finite sample)."""
    time, pressure = np.asarray(time), np.asarray(pressure)
    out = []
    for t0 in around:
        m = (time >= t0 - half_window) & (time <= t0 + half_window) & np.isfinite(pressure)
        if not m.any() or not covers(time, t0 - half_window, t0 + half_window):
            out.append((np.nan, np.nan))
            continue
        k = np.flatnonzero(m)[np.argmax(pressure[m])]
        out.append((float(time[k]), float(pressure[k])))
    return out


#: Lateral water impact, first peak over the experiment's 100 repetitions (Botia-Vera et al.
#: 2010): mean and standard deviation [Pa]
SPHERIC10_FIRST_PEAK_SCATTER = (3710.0, 730.0)
#: The pressure impulse of an impact is taken from IMPULSE_LEAD s before the experiment's
#: peak time (where the pressure starts to rise) over each of IMPULSE_WINDOWS s
IMPULSE_LEAD = 0.015
IMPULSE_WINDOWS = (0.040, 0.140)


def impulse(time, pressure, start, end):
    """int_start^end p dt [Pa s] of a record, by the trapezoidal rule over its samples in
    [start, end] (a dry probe's NaN counts as 0 Pa: no liquid, no load); NaN where the
    record does not cover the window (`covers`)."""
    time, pressure = np.asarray(time, dtype=float), np.asarray(pressure, dtype=float)
    if not covers(time, start, end):
        return float("nan")
    m = (time >= start) & (time <= end)
    t, p = time[m], np.nan_to_num(pressure[m], nan=0.0)
    if len(t) < 2:
        return float("nan")
    return float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)))


def impact_summary(time, pressure, t_exp, p_exp):
    """Each SPHERIC Test 10 impact of a record against the experiment's: [(t_peak [s],
    p_peak [Pa], p_peak / the representative run's peak, [impulse / the experiment's
    impulse over each of IMPULSE_WINDOWS from IMPULSE_LEAD before its peak])]. An impact
    whose search window (±IMPACT_HALF_WINDOW) the record does not cover is NaN, and so is
    an impulse whose window it does not cover: a run still on its way reports only what it
    has finished."""
    time, pressure = np.asarray(time, dtype=float), np.asarray(pressure, dtype=float)
    out = []
    peaks = impact_peaks(time, pressure, [te for te, _ in SPHERIC10_IMPACTS])
    for (te, pe), (tr, pr) in zip(SPHERIC10_IMPACTS, peaks):
        ratios = []
        for w in IMPULSE_WINDOWS:
            a, b = te - IMPULSE_LEAD, te - IMPULSE_LEAD + w
            ratios.append(impulse(time, pressure, a, b) / impulse(t_exp, p_exp, a, b))
        out.append((tr, pr, pr / pe, ratios))
    return out


def sample_rows(time, every, phase=0.0):
    """Indices of the rows a coarser output would have kept: for each time phase + k every
    within the record, the first row at or after it (each row at most once). A 1 ms
    record sampled this way shows what an output every 10 ms, like the reference code's,
    would have caught of a few-millisecond impact pulse."""
    time = np.asarray(time)
    grid = np.arange(phase, time[-1] + 0.5 * every, every)
    idx = np.searchsorted(time, grid - 1e-9 * every)
    return np.unique(idx[idx < len(time)])


def ringing(time, pressure, start, end, degree=3):
    """(rms [Pa], dominant period [s]) of the pressure oscillation in [start, end]: the
    record minus a least-squares polynomial of `degree` in time (which takes out the slow
    sloshing load, whose 1.6 s period is long against a window of a few tenths of a
    second), and the period of the largest peak of its Hann-windowed spectrum. After a
    wall impact a weakly compressible liquid rings at an acoustic period set by c0 and the
    depth; this measures how much of that a scheme leaves. Dry samples (NaN) are left out;
    (nan, nan) when too few samples remain or the record does not cover the window."""
    time, pressure = np.asarray(time), np.asarray(pressure)
    if not covers(time, start, end):
        return float("nan"), float("nan")
    m = (time >= start) & (time <= end) & np.isfinite(pressure)
    t, p = time[m], pressure[m]
    if len(t) < 2 * (degree + 2):
        return float("nan"), float("nan")
    x = (t - t.mean()) / (t.max() - t.min())             # well-conditioned fit
    wave = p - np.polyval(np.polyfit(x, p, degree), x)
    step = float(np.mean(np.diff(t)))
    spectrum = np.abs(np.fft.rfft(wave * np.hanning(len(wave))))
    freq = np.fft.rfftfreq(len(wave), step)
    k = 1 + int(np.argmax(spectrum[1:]))
    return float(wave.std()), float(1.0 / freq[k])


def drift(ds: xr.Dataset, late_window=5.0) -> dict:
    """Relative change from the first to the last row of the drift diagnostics:
    volume, kernel-sum density mean, potential and kinetic energy (E/E_p(0)); and, since
    the sloshing makes E_p oscillate by a few per cent, the same changes of the means over
    the last `late_window` seconds (keys ending in _late)."""
    first, last = ds.isel(time=0), ds.isel(time=-1)
    late = ds.sel(time=slice(float(ds.time[-1]) - late_window, None)).mean("time")
    ep0 = float(first.potential_energy)
    return {"t_end": float(ds.time[-1]),
            "volume": float(last.volume / first.volume - 1.0),
            "kernel_density": float(last.kernel_density_mean / first.kernel_density_mean - 1.0),
            "potential_energy": float(last.potential_energy / ep0 - 1.0),
            "kinetic_energy_over_ep0": float(last.kinetic_energy / ep0),
            "kernel_density_late": float(late.kernel_density_mean
                                         / first.kernel_density_mean - 1.0),
            "potential_energy_late": float(late.potential_energy / ep0 - 1.0)}


def window_stats(ds: xr.Dataset, window=5.0) -> list[dict]:
    """The drift diagnostics over consecutive windows [0, w), [w, 2w), ... of `window` s
    (the last one ends at the run's last row: shorter, or a little longer where the run
    ends just past a window edge): the mean, minimum and
    maximum of the inner kernel-sum density ratio ρ̃/ρref, the mean of E_p/E_p(0) and,
    where the run has them, the mean centre elevation [m] and the means of the rms of
    ⟨∇·u⟩ [1/s] over the inner and the surface particles (nan where absent). Means over
    whole sloshing periods take out the oscillation that end points keep."""
    t = ds.time.values
    ep = ds.potential_energy.values / float(ds.potential_energy[0])
    kd = ds.kernel_density_mean.values
    optional = {key: ds[var].values if var in ds else None for key, var in (
        ("elevation_centre_mean", "elevation_centre"),
        ("divu_rms_inner_mean", "divu_rms_inner"), ("divu_rms_surface_mean", "divu_rms_surface"))}
    starts = list(np.arange(0.0, t[-1], window))
    if len(starts) > 1 and t[-1] - starts[-1] < 0.01 * window:
        starts.pop()        # a run that ends just past a window edge: no one-row window
    rows = []
    for k, start in enumerate(starts):
        if k == len(starts) - 1:
            end = float(t[-1])
            m = (t >= start) & (t <= end)
        else:
            end = start + window
            m = (t >= start) & (t < end)
        rows.append({"start": float(start), "end": float(end),
                     "kernel_density_mean": float(kd[m].mean()),
                     "kernel_density_min": float(kd[m].min()),
                     "kernel_density_max": float(kd[m].max()),
                     "potential_energy_mean": float(ep[m].mean()),
                     **{key: float(v[m].mean()) if v is not None else float("nan")
                        for key, v in optional.items()}})
    return rows


def nearest_neighbour_distance(pos, chunk=256):
    """Distance [m] from each point of `pos` (n, dim) to its nearest other point (inf for
    a single point): a measure of how the particles are arranged that the kernel sum mixes
    with their number density. Exact brute force in row chunks, so an isolated splash
    particle gets its true distance rather than "none within the kernel support"; memory
    ~chunk * n * dim * 8 bytes (n = 10^4: 41 MB, 2.4 s on this machine)."""
    pos = np.asarray(pos, dtype=float)
    out = np.full(len(pos), np.inf)
    for a in range(0, len(pos), chunk):
        d2 = ((pos[a:a + chunk, None, :] - pos[None, :, :]) ** 2).sum(axis=-1)
        d2[np.arange(len(d2)), np.arange(a, a + len(d2))] = np.inf
        out[a:a + chunk] = np.sqrt(d2.min(axis=1))
    return out


def rotation_about(centre, pos, vel, mass, omega, radius, rings=10):
    """How far a 2-D liquid (x-z positions `pos` [m], velocities `vel` [m/s], masses
    `mass`) turns with a container of radius `radius` [m] rotating at `omega` [rad/s]
    (counter-clockwise positive) about `centre`: (L / L_solid, ring radii / radius, ring
    u_theta / (omega radius)), L = sum m (r x u) and L_solid = sum m omega |r|^2 the
    angular momentum it would have in solid rotation, and the mean azimuthal velocity of
    the particles in each of `rings` equal-width rings at their mean radius (the quantities
    of parsph.analytic.spin_up_angular_momentum and spin_up_velocity)."""
    d = np.asarray(pos, dtype=float) - np.asarray(centre, dtype=float)
    vel = np.asarray(vel, dtype=float)
    mass = np.asarray(mass, dtype=float)
    r = np.hypot(d[:, 0], d[:, 1])
    moment = d[:, 0] * vel[:, 1] - d[:, 1] * vel[:, 0]
    ratio = float(np.sum(mass * moment) / (omega * np.sum(mass * r * r)))
    ring = np.minimum((r / radius * rings).astype(int), rings - 1)
    count = np.bincount(ring, minlength=rings)
    filled = count > 0
    mean_r = np.bincount(ring, weights=r, minlength=rings)[filled] / count[filled]
    u_theta = np.bincount(ring, weights=moment / np.maximum(r, 1e-300),
                          minlength=rings)[filled] / count[filled]
    return ratio, mean_r / radius, u_theta / (omega * radius)


def spin_up_against_analytic(case, kind, pos, vel, mass, time, omega):
    """A spin-up state (the particles' kind, x-z pos, vel and mass at `time` [s] of a full
    circular-tank `case` turning at `omega` [rad/s]) beside its analytic solution:
    (L / L_solid, ring radii / R, ring u_theta / (omega R)) of rotation_about and the
    analytic L / L_solid and ring u_theta / (omega R) (parsph.analytic)."""
    fluid = np.asarray(kind) == FLUID
    tank, nu = case.tank, case.physics.nu
    ratio, x, u = rotation_about(tank.centre, pos[fluid], vel[fluid], mass[fluid], omega,
                                 tank.radius)
    return (ratio, x, u, spin_up_angular_momentum(time, nu, tank.radius),
            spin_up_velocity(x * tank.radius, time, nu, tank.radius))


def checkpoint_diagnostics(out_dir) -> xr.Dataset:
    """The time-series diagnostics (volume, kernel-sum density, energies, divergence,
    probes, ...) recomputed from each intact checkpoint of a run: the state is rebuilt
    as a restart would (one rank), so at a checkpoint's time the values equal the in-run
    time series row of that step up to the summation order."""
    from .diagnostics import Diagnostics
    from .io.checkpoint import read_checkpoint
    from .parallel import SerialDomain
    from .restart import case_from_checkpoint
    from .simulation import build_solver
    d = _check_dir(out_dir)
    times, rows = [], []
    for _, path in reversed(list_checkpoints(d)):
        try:
            fields, attrs = read_checkpoint(path, SerialDomain(None))
        except StateFileError:
            continue
        _, case = case_from_checkpoint(attrs, [], d)
        solver = build_solver(case, SerialDomain(None), (fields, attrs))
        times.append(solver.time)
        rows.append(Diagnostics(solver, attrs.get("probe_windows")).row())
    if not rows:
        raise StateFileError(f"{d}: no intact checkpoints")
    return xr.Dataset({k: ("time", np.array([r[k] for r in rows])) for k in rows[0]},
                      coords={"time": ("time", np.array(times))})
