"""Field snapshots (parsph.io.fields) read back through VTK's XDMF reader, as ParaView does.

Uses vtkXdmf3Reader (vtkmodules.vtkIOXdmf3) when the installed vtk wheel has it, otherwise
vtkXdmfReader (vtkmodules.vtkIOXdmf2); the PyPI wheel (9.x) ships only the latter.  vtk is a
declared test dependency (scripts/setup): a missing vtk is an import error, not a skip.
Only VTK's IO modules are used, so no display is needed.
"""
from __future__ import annotations

import h5py
import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

try:
    from vtkmodules.vtkIOXdmf3 import vtkXdmf3Reader as XdmfReader
except ImportError:
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader as XdmfReader

from parsph.io.fields import write_fields


def _particles(n, dim, seed):
    rng = np.random.default_rng(seed)
    return {"pos": rng.random((n, dim)) * [1.0, 0.5, 0.3][:dim],
            "vel": rng.standard_normal((n, dim)),
            "pressure": (1e3 * rng.random(n)).astype(np.float32),
            "kind": rng.integers(0, 3, n).astype(np.int8)}


def _as3(arr):
    """What the reader must see for a position or vector given as (N, 2) or (N, 3)."""
    if arr.shape[1] == 3:
        return arr
    out = np.zeros((arr.shape[0], 3), dtype=arr.dtype)
    out[:, 0], out[:, 2] = arr[:, 0], arr[:, 1]
    return out


def _reader(path):
    r = XdmfReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    return r


def _time_steps(reader):
    info = reader.GetOutputInformation(0)
    key = vtkStreamingDemandDrivenPipeline.TIME_STEPS()
    return list(info.Get(key)) if info.Has(key) else []


def _dataset(reader, time=None):
    if time is None:
        reader.Update()
    else:
        reader.UpdateTimeStep(time)
    out = reader.GetOutputDataObject(0)
    if out.IsA("vtkMultiBlockDataSet"):  # a reader that wraps grids in blocks
        assert out.GetNumberOfBlocks() == 1
        out = out.GetBlock(0)
    return out


def _check(ds, src):
    n = src["pos"].shape[0]
    assert ds.GetNumberOfPoints() == n
    pts = vtk_to_numpy(ds.GetPoints().GetData())
    assert pts.shape == (n, 3)
    np.testing.assert_allclose(pts, _as3(src["pos"]), rtol=0, atol=1e-12)
    pd = ds.GetPointData()
    vel = pd.GetArray("vel")
    assert vel is not None and vel.GetNumberOfComponents() == 3
    np.testing.assert_allclose(vtk_to_numpy(vel), _as3(src["vel"]), rtol=0, atol=1e-12)
    for name in ("pressure", "kind"):
        arr = pd.GetArray(name)
        assert arr is not None and arr.GetNumberOfComponents() == 1, name
        np.testing.assert_array_equal(vtk_to_numpy(arr), src[name], err_msg=name)


@pytest.mark.parametrize("dim", [2, 3])
def test_vtk_reads_snapshots_and_collection(tmp_path, dim):
    times = [0.0, 0.25]
    snaps = [_particles(300, dim, seed=1), _particles(280, dim, seed=2)]
    for k, (t, src) in enumerate(zip(times, snaps)):
        write_fields(tmp_path, k, t, src)
    fdir = tmp_path / "fields"
    for k, src in enumerate(snaps):
        with h5py.File(fdir / f"fields_{k:06d}.h5", "r") as f:
            assert f.attrs["dim"] == dim and f.attrs["format_version"] == 1
            assert f["pos"].shape == (len(src["pos"]), dim) and f["vel"].shape[1] == 3
        r = _reader(fdir / f"fields_{k:06d}.xmf")
        assert _time_steps(r) == [times[k]]
        _check(_dataset(r), src)

    coll = _reader(fdir / "fields.xmf")
    assert _time_steps(coll) == times
    for t, src in zip(times, snaps):
        _check(_dataset(coll, t), src)


def test_dimension_mismatch_names_the_field(tmp_path):
    n = 5
    with pytest.raises(ValueError, match="'vel'"):
        write_fields(tmp_path, 0, 0.0, {"pos": np.zeros((n, 3)), "vel": np.zeros((n, 2))})
    with pytest.raises(ValueError, match="'force'"):
        write_fields(tmp_path, 0, 0.0, {"pos": np.zeros((n, 2)), "force": np.zeros((n, 3))})
    with pytest.raises(ValueError, match="pos"):
        write_fields(tmp_path, 0, 0.0, {"pos": np.zeros((n, 4))})
    assert not (tmp_path / "fields" / "fields_000000.h5").exists()
