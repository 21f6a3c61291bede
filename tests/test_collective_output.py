"""Field snapshots and final.h5 written by every rank together (parsph.io.collective), each
rank its slab of the gid-sorted rows (Domain.in_gid_order), under mpiexec:

  * a run's final.h5 and snapshots hold the same data, row for row (gid ascending), on
    1, 2 and 3 ranks (2-D) and on 1 and 3 ranks (3-D);
  * the gid-order redistribution is right with lost particles and a rank without rows;
  * a full disk is a WriteError on every rank and leaves nothing behind;
  * no rank hands HDF5 or allocates more than about its share of a file.

The processes are waited on for as long as they make progress (tests/faults.py).
"""
import glob
import json
import os
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from faults import mount_tmpfs, run_watched, umount
from mpitools import MPIEXEC, ROOT, RUNS, mpi_env, run_parsph

from parsph.io.fields import read_index
from parsph.io.state import read_state
from parsph.parallel import SerialDomain

SHORT = ["time.max_steps=40", "output.fields_every=0.002", "output.timeseries_every=0.002",
         "output.progress_every=1e9"]
SHORT_3D = ["time.max_steps=12", "output.fields_every=0.0015", "output.timeseries_every=0.0015",
            "output.progress_every=1e9"]
# attributes of final.h5 that say how the run was spread over the ranks
RANK_ATTRS = {"ranks", "n_migrated", "n_rebalances"}


def mpi_script(n, script, *args):
    cmd = [MPIEXEC, "-n", str(n), sys.executable, "-m", "mpi4py",
           str(ROOT / "tests" / "mpi" / script), *map(str, args)]
    return run_watched(cmd, env=mpi_env())


def h5_content(path):
    """({dataset path: array}, {attribute: value}, [attribute names in stored order])."""
    data = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: data.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
        attrs = {k: f.attrs[k] for k in f.attrs}
        return data, attrs, list(f.attrs)


def assert_same_file(a, b, gid, skip_attrs=()):
    """Files a and b hold the same datasets (dtype, shape, every value, row order: `gid`
    ascending) and the same attributes in the same order, but for `skip_attrs`."""
    da, aa, order_a = h5_content(a)
    db, ab, order_b = h5_content(b)
    assert sorted(da) == sorted(db), (a, b)
    assert np.all(np.diff(da[gid]) > 0) and np.all(np.diff(db[gid]) > 0), (a, b)
    for name in da:
        assert da[name].dtype == db[name].dtype, (b, name)
        assert np.array_equal(da[name], db[name]), (b, name)
    assert order_a == order_b, (a, b)
    for key in set(aa) - set(skip_attrs):
        assert np.array_equal(aa[key], ab[key]), (b, key, aa[key], ab[key])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The 2-D demo (3008 particles) on 1-3 ranks and the small 3-D dam break on 1 and 3,
    each with a few field snapshots and final.h5."""
    base = tmp_path_factory.mktemp("collective")
    made = {(2, n): run_parsph(n, RUNS / "demo.toml", base / f"2d-n{n}", SHORT)
            for n in (1, 2, 3)}
    case3 = ROOT / "tests" / "cases" / "dambreak3d_small.toml"
    made.update({(3, n): run_parsph(n, case3, base / f"3d-n{n}", SHORT_3D) for n in (1, 3)})
    return made


@pytest.mark.parametrize("dim, n", [(2, 2), (2, 3), (3, 3)])
def test_outputs_are_the_same_rows_on_any_rank_count(runs, dim, n):
    one, many = runs[dim, 1], runs[dim, n]
    assert_same_file(one / "final.h5", many / "final.h5", "particles/gid", RANK_ATTRS)
    snapshots = sorted(p.name for p in (one / "fields").glob("fields_*.h5"))
    assert len(snapshots) >= 3
    assert snapshots == sorted(p.name for p in (many / "fields").glob("fields_*.h5"))
    for name in snapshots:
        assert_same_file(one / "fields" / name, many / "fields" / name, "gid")
    # the text files describe the same N, dtypes and shapes
    for name in ["index.json", "fields.xmf"] + [s[:-3] + ".xmf" for s in snapshots]:
        assert (one / "fields" / name).read_text() == (many / "fields" / name).read_text()
    assert [e["file"] for e in read_index(many)] == snapshots
    fields, attrs = read_state(many / "final.h5")
    with h5py.File(many / "fields" / snapshots[-1], "r") as last:
        assert attrs["ranks"] == n and len(fields["gid"]) == last.attrs["n_particles"]


@pytest.mark.parametrize("n", [2, 3, 4])
def test_gid_order_with_lost_particles_and_a_rank_without_rows(n):
    res = mpi_script(n, "gid_order.py")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert res.stdout.count("in_gid_order ok") == n, res.stdout


def test_gid_order_on_one_rank():
    gid = np.array([40, 3, 17, 9])
    rows, first, n = SerialDomain(None).in_gid_order(
        {"v": np.arange(8.0).reshape(4, 2), "gid": gid})
    assert (first, n) == (0, 4) and list(rows) == ["v", "gid"]
    assert rows["gid"].tolist() == [3, 9, 17, 40]
    assert rows["v"].tolist() == [[2, 3], [6, 7], [4, 5], [0, 1]]


def test_a_full_disk_stops_a_snapshot_and_the_final_state_on_every_rank(tmp_path):
    disk = mount_tmpfs(tmp_path / "disk", "16m")
    try:
        res = mpi_script(2, "output_full_disk.py", disk, tmp_path / "index-before.json")
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        out = disk / "out"
        lines = sorted(res.stdout.splitlines())
        assert lines == sorted(
            f"rank {r}: {what}: WriteError: cannot write {out}/{victim}: No space left on "
            f"device" for r in (0, 1)
            for what, victim in [("snapshot", "fields/fields_000001.h5"),
                                 ("final", "final.h5")]), res.stdout
        left = sorted(p.name for p in out.rglob("*"))
        assert left == ["fields", "fields.xmf", "fields_000000.h5", "fields_000000.xmf",
                        "index.json"], left
        fields_dir = out / "fields"
        assert (fields_dir / "index.json").read_bytes() == \
            (tmp_path / "index-before.json").read_bytes()
        assert [e["index"] for e in read_index(out)] == [0]
        with h5py.File(fields_dir / "fields_000000.h5", "r") as f:
            assert f["gid"][()].tolist() == list(range(40_000))
    finally:
        umount(disk)


def test_no_rank_writes_or_holds_more_than_its_share(tmp_path):
    n = 4
    records = tmp_path / "records"
    records.mkdir()
    out = tmp_path / "out"
    # the demo at dp = 2.5 mm (17,896 particles), snapshots every 0.1 ms
    res = mpi_script(n, "output_rows.py", RUNS / "demo.toml", out, records,
                     "time.max_steps=3", "output.fields_every=0.0001", "particles.dp=0.0025",
                     "output.progress_every=1e9")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    ranks = [json.loads(Path(p).read_text()) for p in sorted(glob.glob(f"{records}/*.json"))]
    assert [r["rank"] for r in ranks] == list(range(n))
    files = ["final.h5"] + sorted(os.path.basename(p) for p in glob.glob(f"{out}/fields/*.h5"))
    assert len(files) >= 4
    for name in files:
        path = out / name if name == "final.h5" else out / "fields" / name
        with h5py.File(path, "r") as f:
            total = int(f.attrs["n_particles"])
            group = f["particles"] if name == "final.h5" else f
            datasets = sorted(group)
            nbytes = sum(group[d].nbytes for d in datasets)
        share = total / n
        rows = {}           # dataset: [rows each rank wrote]
        for r in ranks:
            for file, dataset, k in r["writes"]:
                if file == name + ".tmp":
                    rows.setdefault(dataset.rsplit("/", 1)[1], []).append(k)
            # what the writer allocated while writing, numpy arrays included (its slab, the
            # padded copies of a snapshot's vectors, one field in flight, the bookkeeping;
            # measured 1.4 shares for final.h5, 1.85 for a snapshot): below 2.5 shares,
            # so below two thirds of the file on four ranks
            assert r["peaks"][name] < 2.5 * nbytes / n, (name, r["rank"], r["peaks"][name])
        assert sorted(rows) == datasets, name
        for dataset, per_rank in rows.items():
            assert len(per_rank) == n and sum(per_rank) == total, (name, dataset, per_rank)
            assert max(per_rank) <= share * 1.01 + 1, (name, dataset, per_rank, share)
