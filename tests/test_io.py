"""Tests for parsph.io (state files, time series, field snapshots) and parsph.analysis."""
from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
import xarray as xr

from parsph.analysis import open_fields, open_run
from parsph.io.fields import write_fields
from parsph.io.state import (FieldDiff, StateFileError, WriteError, diff_states, format_diff,
                             read_state, write_state)
from parsph.io.timeseries import TimeseriesWriter, read_timeseries

XI = "{http://www.w3.org/2001/XInclude}include"


def _state(n=50, seed=0):
    rng = np.random.default_rng(seed)
    gid = rng.permutation(np.arange(1000, 1000 + n, dtype=np.int64) * 3)
    return {
        "gid": gid,
        "pos": rng.random((n, 2)),
        "vel": rng.standard_normal((n, 2)).astype(np.float32),
        "rho": 1000.0 + rng.random(n),
        "kind": rng.integers(0, 3, n).astype(np.int8),
        "flag": rng.random(n) > 0.5,
    }


ATTRS = {"time": 1.25, "step": 4000, "scheme": "delta-R-SPH", "dx": np.float32(0.01),
         "gravity": np.array([0.0, -9.81]), "config": {"case": "sloshing", "nx": [40, 20]}}


# ----------------------------------------------------------------------------- state
def test_state_round_trip_sorted_bit_for_bit(tmp_path):
    fields = _state()
    path = tmp_path / "final.h5"
    write_state(path, fields, ATTRS)
    out, attrs = read_state(path)
    order = np.argsort(fields["gid"])
    assert set(out) == set(fields)
    assert np.all(np.diff(out["gid"]) > 0)
    for name, arr in fields.items():
        assert out[name].dtype == arr.dtype, name
        assert out[name].shape == arr.shape, name
        assert out[name].tobytes() == arr[order].tobytes(), name
    assert attrs["time"] == 1.25 and attrs["step"] == 4000 and attrs["scheme"] == "delta-R-SPH"
    assert attrs["config"] == {"case": "sloshing", "nx": [40, 20]}
    assert "config_json" not in attrs and "complete" not in attrs
    np.testing.assert_array_equal(attrs["gravity"], [0.0, -9.81])
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "parsph-state"
        assert f.attrs["format_version"] == 1
        assert f.attrs["n_particles"] == 50
        assert f.attrs["complete"] == 1
        assert list(f.attrs)[-1] == "complete"
        assert json.loads(f.attrs["config_json"]) == ATTRS["config"]
        ds = f["particles/rho"]
        assert ds.chunks is None and ds.compression is None
    sub, _ = read_state(path, fields=["gid", "rho"])
    assert set(sub) == {"gid", "rho"}
    assert not list(tmp_path.glob("*.tmp-*"))


def test_state_rejects_bad_input(tmp_path):
    f = _state(5)
    with pytest.raises(ValueError, match="gid"):
        write_state(tmp_path / "a.h5", {k: v for k, v in f.items() if k != "gid"}, {})
    dup = dict(f, gid=np.array([1, 2, 2, 3, 4]))
    with pytest.raises(ValueError, match="unique"):
        write_state(tmp_path / "a.h5", dup, {})
    with pytest.raises(ValueError, match="first dimension"):
        write_state(tmp_path / "a.h5", dict(f, rho=np.zeros(4)), {})
    with pytest.raises(ValueError, match="reserved"):
        write_state(tmp_path / "a.h5", f, {"complete": 1})
    assert not os.path.exists(tmp_path / "a.h5")


def test_state_without_complete_is_rejected(tmp_path):
    path = tmp_path / "final.h5"
    write_state(path, _state(), ATTRS)
    with h5py.File(path, "r+") as f:
        del f.attrs["complete"]
    with pytest.raises(StateFileError, match="incomplete") as exc:
        read_state(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_state_missing_and_foreign_files(tmp_path):
    with pytest.raises(StateFileError, match="no such file"):
        read_state(tmp_path / "nope.h5")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(StateFileError, match="HDF5"):
        read_state(tmp_path / "text.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(StateFileError, match="not a parsph-state file"):
        read_state(tmp_path / "other.h5")
    write_state(tmp_path / "ok.h5", _state(), {})
    with pytest.raises(StateFileError, match="'nosuch'"):
        read_state(tmp_path / "ok.h5", fields=["nosuch"])
    assert issubclass(StateFileError, ValueError)


def _by_name(diffs):
    return {d.name: d for d in diffs}


def test_diff_identical_copy(tmp_path):
    fields = _state()
    write_state(tmp_path / "a.h5", fields, ATTRS)
    write_state(tmp_path / "b.h5", fields, ATTRS)
    diffs = diff_states(tmp_path / "a.h5", tmp_path / "b.h5")
    assert all(isinstance(d, FieldDiff) for d in diffs)
    assert {d.name for d in diffs} == set(fields) | {"@time", "@step"}
    assert diffs[0].name == "gid"
    for d in diffs:
        assert d.identical and d.n_differing == 0 and d.max_abs_diff == 0.0, d
    text = format_diff(diffs)
    assert len(text.splitlines()) == len(diffs)
    assert "DIFFERENT" not in text


def test_diff_one_ulp(tmp_path):
    fields = _state()
    write_state(tmp_path / "a.h5", fields, ATTRS)
    changed = {k: v.copy() for k, v in fields.items()}
    i = 17
    changed["rho"][i] = np.nextafter(changed["rho"][i], np.inf)
    ulp = float(changed["rho"][i] - fields["rho"][i])
    assert ulp > 0
    write_state(tmp_path / "b.h5", changed, dict(ATTRS, time=1.5))
    d = _by_name(diff_states(tmp_path / "a.h5", tmp_path / "b.h5"))
    assert not d["rho"].identical
    assert d["rho"].n_differing == 1
    assert d["rho"].max_abs_diff == ulp
    assert all(d[k].identical for k in fields if k != "rho")
    assert not d["@time"].identical and d["@time"].max_abs_diff == 0.25
    assert d["@step"].identical
    line = next(l for l in format_diff(d.values()).splitlines() if l.startswith("rho"))
    assert "DIFFERENT" in line and "n=1" in line and "max|Δ|=" in line


def test_diff_signed_zero_and_nan(tmp_path):
    n = 6
    base = {"gid": np.arange(n, dtype=np.int64), "p": np.zeros(n),
            "q": np.array([np.nan, 1.0, 2.0, 3.0, 4.0, 5.0])}
    other = {k: v.copy() for k, v in base.items()}
    other["p"][2] = -0.0
    other["q"][4] = np.nan  # NaN on one side only
    write_state(tmp_path / "a.h5", base, {})
    write_state(tmp_path / "b.h5", other, {})
    d = _by_name(diff_states(tmp_path / "a.h5", tmp_path / "b.h5"))
    assert not d["p"].identical and d["p"].n_differing == 1 and d["p"].max_abs_diff == 0.0
    # the NaN in row 0 is the same bit pattern on both sides: not a difference
    assert not d["q"].identical and d["q"].n_differing == 1
    assert d["q"].max_abs_diff == 0.0 and "NaN" in d["q"].note
    # same NaN bit pattern both sides is identical
    d2 = _by_name(diff_states(tmp_path / "a.h5", tmp_path / "a.h5"))
    assert d2["q"].identical


def test_diff_missing_gid_and_dataset(tmp_path):
    fields = _state(20)
    write_state(tmp_path / "a.h5", fields, {"time": 1.0})
    keep = np.ones(20, bool)
    keep[[3, 11]] = False
    fewer = {k: v[keep] for k, v in fields.items() if k != "flag"}
    fewer["rho"] = fewer["rho"].copy()
    fewer["rho"][0] += 1.0
    write_state(tmp_path / "b.h5", fewer, {})
    d = _by_name(diff_states(tmp_path / "a.h5", tmp_path / "b.h5"))
    assert not d["gid"].identical
    assert "2 id(s) only in A" in d["gid"].note and "0 only in B" in d["gid"].note
    assert d["gid"].n_differing == 2
    assert d["pos"].identical  # common particles compared
    assert d["rho"].n_differing == 1 and d["rho"].max_abs_diff == pytest.approx(1.0)
    assert not d["flag"].identical and "only in A" in d["flag"].note
    assert not d["@time"].identical and "only in A" in d["@time"].note
    assert "@step" not in d
    text = format_diff(d.values())
    assert "flag" in text and "dataset only in A" in text


# ----------------------------------------------------------------------------- atomic
def test_interrupted_atomic_writes_leave_nothing(tmp_path, monkeypatch):
    def boom(src, dst):
        raise OSError("simulated crash before rename")

    monkeypatch.setattr(os, "replace", boom)
    # a failed write is a WriteError naming the file and the system's reason
    with pytest.raises(WriteError, match="final.h5: simulated"):
        write_state(tmp_path / "final.h5", _state(), {})
    with pytest.raises(WriteError, match="fields_000000.h5: simulated"):
        write_fields(tmp_path, 0, 0.0, {"pos": np.zeros((3, 2))})
    with pytest.raises(WriteError, match="timeseries.h5: simulated"):
        TimeseriesWriter(tmp_path / "timeseries.h5", ["e"], {})
    assert not (tmp_path / "final.h5").exists()
    assert not (tmp_path / "timeseries.h5").exists()
    assert not (tmp_path / "fields" / "fields_000000.h5").exists()
    leftovers = [p.name for p in tmp_path.rglob("*") if p.is_file()]
    assert leftovers == []


def test_interrupted_rewrite_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "final.h5"
    write_state(path, _state(seed=1), {"step": 1})
    monkeypatch.setattr(os, "replace", lambda s, d: (_ for _ in ()).throw(OSError("crash")))
    with pytest.raises(WriteError):
        write_state(path, _state(seed=2), {"step": 2})
    monkeypatch.undo()
    _, attrs = read_state(path)
    assert attrs["step"] == 1


# ----------------------------------------------------------------------------- timeseries
VARS = ["step", "ekin", "epot", "n_fluid", "n_lost"]


def _row(i):
    return {"step": 100 * i, "ekin": 0.5 + i / 7, "epot": -np.pi * i, "n_fluid": 800 - (i > 5),
            "n_lost": int(i > 5)}


def test_timeseries_round_trip(tmp_path):
    path = tmp_path / "timeseries.h5"
    attrs = {"case": "sloshing", "config": {"a": 1}}
    with TimeseriesWriter(path, VARS, attrs) as w:
        for i in range(10):
            w.append(0.1 * i, _row(i))
            assert w.rows == i + 1
    data, got = read_timeseries(path)
    assert list(data) == ["time", *VARS]
    assert data["time"].tobytes() == np.array([0.1 * i for i in range(10)]).tobytes()
    for v in VARS:
        assert data[v].dtype == np.float64
        assert data[v].tobytes() == np.array([float(_row(i)[v]) for i in range(10)]).tobytes()
    assert got == {"case": "sloshing", "config": {"a": 1}}
    with h5py.File(path, "r") as f:
        assert f["ekin"].maxshape == (None,) and f["ekin"].chunks is not None


def test_timeseries_append_errors(tmp_path):
    with TimeseriesWriter(tmp_path / "ts.h5", ["a", "b"], {}) as w:
        with pytest.raises(KeyError, match="b"):
            w.append(0.0, {"a": 1.0})
        with pytest.raises(KeyError, match="c"):
            w.append(0.0, {"a": 1.0, "b": 2.0, "c": 3.0})
        w.append(0.0, {"a": 1.0, "b": 2.0})
        with pytest.raises(ValueError, match="increase"):
            w.append(0.0, {"a": 1.0, "b": 2.0})
        assert w.rows == 1
    with pytest.raises(ValueError):
        TimeseriesWriter(tmp_path / "ts2.h5", ["time", "a"], {})


def test_timeseries_readable_while_open(tmp_path):
    path = tmp_path / "ts.h5"
    w = TimeseriesWriter(path, ["a"], {})
    try:
        for i in range(3):
            w.append(float(i), {"a": 2.0 * i})
        data, _ = read_timeseries(path)
        assert data["a"].tolist() == [0.0, 2.0, 4.0]
    finally:
        w.close()


def test_timeseries_resume(tmp_path):
    path = tmp_path / "timeseries.h5"
    with TimeseriesWriter(path, VARS, {"case": "x"}) as w:
        for i in range(10):
            w.append(0.1 * i, _row(i))
    # restart from a checkpoint taken after row 6: rows 6..9 are replaced
    with TimeseriesWriter(path, list(reversed(VARS)), {"case": "x"}, resume_rows=6) as w:
        assert w.rows == 6
        with pytest.raises(ValueError):
            w.append(0.5, _row(5))  # earlier than the last kept row
        for i in range(6, 10):
            w.append(0.1 * i + 0.01, _row(i))
        assert w.rows == 10
    data, _ = read_timeseries(path)
    t = data["time"]
    assert t.shape == (10,)
    assert np.all(np.diff(t) > 0) and np.unique(t).size == 10
    assert t[5] == 0.5 and t[6] == 0.1 * 6 + 0.01
    assert data["step"].tolist() == [100.0 * i for i in range(10)]


def test_timeseries_resume_errors(tmp_path):
    path = tmp_path / "timeseries.h5"
    with TimeseriesWriter(path, ["a", "b"], {}) as w:
        w.append(0.0, {"a": 0.0, "b": 0.0})
    with pytest.raises(StateFileError, match="variable set"):
        TimeseriesWriter(path, ["a", "c"], {}, resume_rows=1)
    with pytest.raises(StateFileError, match="has only 1 complete rows, the checkpoint needs 5"):
        TimeseriesWriter(path, ["a", "b"], {}, resume_rows=5)
    with pytest.raises(StateFileError, match="no such file"):
        TimeseriesWriter(tmp_path / "none.h5", ["a"], {}, resume_rows=0)
    write_state(tmp_path / "state.h5", _state(3), {})
    with pytest.raises(StateFileError, match="parsph-timeseries"):
        read_timeseries(tmp_path / "state.h5")


# ----------------------------------------------------------------------------- analysis
def test_open_run(tmp_path):
    with TimeseriesWriter(tmp_path / "timeseries.h5", VARS,
                          {"case": "sloshing", "dx": 0.01, "config": {"nx": 40}}) as w:
        for i in range(4):
            w.append(0.25 * i, _row(i))
    ds = open_run(tmp_path)
    assert isinstance(ds, xr.Dataset)
    assert "time" in ds.coords and ds["time"].dims == ("time",)
    assert ds.sizes["time"] == 4
    assert ds["step"].dtype == np.int64 and ds["step"].values.tolist() == [0, 100, 200, 300]
    assert ds["n_fluid"].dtype == np.int64 and ds["n_lost"].dtype == np.int64
    assert ds["ekin"].dtype == np.float64
    assert ds.attrs["case"] == "sloshing" and ds.attrs["dx"] == 0.01
    assert json.loads(ds.attrs["config_json"]) == {"nx": 40}
    ds.to_netcdf(tmp_path / "ts.nc")  # attrs are netCDF-compatible


def test_open_run_missing(tmp_path):
    with pytest.raises(StateFileError, match="no such output directory"):
        open_run(tmp_path / "missing")
    with pytest.raises(StateFileError, match="timeseries.h5"):
        open_run(tmp_path)
    with pytest.raises(StateFileError):
        open_fields(tmp_path)


# ----------------------------------------------------------------------------- fields
def _snapshot(n, seed):
    rng = np.random.default_rng(seed)
    return {"pos": rng.random((n, 2)), "vel": rng.standard_normal((n, 2)),
            "rho": rng.random(n).astype(np.float32), "kind": rng.integers(0, 3, n),
            "free_surface": rng.random(n) > 0.7}


def _check_grid(grid, fields_dir, n):
    """Check one Uniform grid against its HDF5 file; return its time."""
    topo = grid.find("Topology")
    assert topo.get("TopologyType") == "Polyvertex" and topo.get("NumberOfElements") == str(n)
    geom = grid.find("Geometry")
    assert geom.get("GeometryType") == "XYZ"
    items = [(None, geom.find("DataItem"))] + [
        (a, a.find("DataItem")) for a in grid.findall("Attribute")]
    for attr, item in items:
        fname, dset = item.text.strip().split(":")
        with h5py.File(fields_dir / fname, "r") as f:
            arr = f[dset]
            dims = tuple(int(x) for x in item.get("Dimensions").split())
            assert dims == arr.shape, item.text
            assert int(item.get("Precision")) == arr.dtype.itemsize
            if attr is not None:
                kind = "Scalar" if arr.ndim == 1 else "Vector"
                assert attr.get("AttributeType") == kind
                if kind == "Vector":
                    assert arr.shape[1] == 3 and np.all(arr[:, 1] == 0)
    return float(grid.find("Time").get("Value"))


def test_fields_xdmf(tmp_path):
    times = [0.0, 0.05, 0.1]
    sizes = [30, 30, 29]
    for k, (t, n) in enumerate(zip(times, sizes)):
        write_fields(tmp_path, k, t, _snapshot(n, k))
    fdir = tmp_path / "fields"
    for k, n in enumerate(sizes):
        root = ET.parse(fdir / f"fields_{k:06d}.xmf").getroot()
        assert root.tag == "Xdmf"
        grid = root.find("Domain/Grid")
        assert _check_grid(grid, fdir, n) == times[k]
        names = {a.get("Name") for a in grid.findall("Attribute")}
        assert names == {"vel", "rho", "kind", "free_surface"}  # pos is the geometry
    with h5py.File(fdir / "fields_000001.h5", "r") as f:
        src = _snapshot(30, 1)
        np.testing.assert_array_equal(f["pos"][()], src["pos"])
        np.testing.assert_array_equal(f["pos3"][:, [0, 2]], src["pos"])
        np.testing.assert_array_equal(f["vel"][:, [0, 2]], src["vel"])
        assert f["rho"].dtype == np.float32 and f.attrs["time"] == 0.05
    # temporal collection
    coll = ET.parse(fdir / "fields.xmf").getroot().find("Domain/Grid")
    assert coll.get("GridType") == "Collection" and coll.get("CollectionType") == "Temporal"
    incs = coll.findall(XI)
    assert len(incs) == 3
    got_times = []
    for inc, n in zip(incs, sizes):
        assert inc.get("xpointer") == "xpointer(//Xdmf/Domain/Grid)"
        grid = ET.parse(fdir / inc.get("href")).getroot().find("Domain/Grid")
        got_times.append(_check_grid(grid, fdir, n))
    assert got_times == times
    assert open_fields(tmp_path) == [(t, fdir / f"fields_{k:06d}.h5") for k, t in enumerate(times)]
    assert not list(fdir.glob("*.tmp-*"))


def test_fields_restart_replaces_later_snapshots(tmp_path):
    for k in range(4):
        write_fields(tmp_path, k, 0.1 * k, _snapshot(10, k))
    write_fields(tmp_path, 2, 0.2 + 1e-3, _snapshot(12, 99))  # restart at snapshot 2
    fdir = tmp_path / "fields"
    index = json.loads((fdir / "index.json").read_text())["snapshots"]
    assert [e["index"] for e in index] == [0, 1, 2]
    assert index[2]["time"] == 0.2 + 1e-3 and index[2]["file"] == "fields_000002.h5"
    coll = ET.parse(fdir / "fields.xmf").getroot().find("Domain/Grid")
    assert [i.get("href") for i in coll.findall(XI)] == [
        "fields_000000.xmf", "fields_000001.xmf", "fields_000002.xmf"]
    with h5py.File(fdir / "fields_000002.h5", "r") as f:
        assert f["pos"].shape == (12, 2)
    # a lost index.json is rebuilt from the snapshot files on disk
    (fdir / "index.json").unlink()
    write_fields(tmp_path, 3, 0.3, _snapshot(10, 3))
    assert [t for t, _ in open_fields(tmp_path)] == [0.0, 0.1, 0.2 + 1e-3, 0.3]


def test_fields_bad_input(tmp_path):
    with pytest.raises(ValueError, match="pos"):
        write_fields(tmp_path, 0, 0.0, {"rho": np.zeros(3)})
    with pytest.raises(ValueError, match="shape"):
        write_fields(tmp_path, 0, 0.0, {"pos": np.zeros((3, 2)), "rho": np.zeros(4)})
    with pytest.raises(ValueError, match="name"):
        write_fields(tmp_path, 0, 0.0, {"pos": np.zeros((3, 2)), "a b": np.zeros(3)})
