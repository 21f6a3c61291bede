"""Particle field snapshots for ParaView (``OUT/fields/``), 2-D or 3-D.

The dimension ``d`` of a snapshot is given by its positions: ``pos`` of shape (N, 2) is the
2-D code's (x, z) plane, ``pos`` of shape (N, 3) is 3-D (x, y, z).  Every vector field of a
snapshot must have the same width ``d`` as ``pos`` (a 3-D ``pos`` with an (N, 2) vector, or a
2-D ``pos`` with an (N, 3) vector, is a ValueError naming the field).

Per snapshot ``k`` (``fields_{k:06d}``)::

    fields_000007.h5    root datasets, one row per particle (N rows), the rows sorted by
                        the particles' ``gid`` when the snapshot has one (a run's do: then
                        a snapshot holds the same rows in the same order on any rank
                        count), else in the order given:
                          pos       (N, d)  the positions as given (float): (x, z) in 2-D,
                                            (x, y, z) in 3-D
                          pos3      (N, 3)  geometry for ParaView: in 2-D (x, 0, z), so that
                                            ParaView's view of the 2-D plane is the x-z plane;
                                            in 3-D (x, y, z), a copy of pos
                          <scalar>  (N,)    any dtype: float, int, bool (stored as uint8)
                          <vector>  (N, 3)  in 2-D a vector (vx, vz) given as (N, 2) is stored
                                            padded as (vx, 0, vz), matching pos3; in 3-D a
                                            vector given as (N, 3) is stored as it is
                        attributes: time, index, n_particles, dim (2 or 3),
                        format = "parsph-fields", format_version = 1,
                        vector_fields (names of the vector datasets)
    fields_000007.xmf   XDMF 3 description: Polyvertex topology, XYZ geometry from /pos3,
                        one node-centred Attribute (Scalar or Vector) per other dataset

and, rewritten after every snapshot::

    fields.xmf          temporal collection xi:including the Grid of every snapshot
                        (open this one in ParaView, "XDMF Reader" or "Xdmf3 Reader")
    index.json          {"format": "parsph-fields-index", "format_version": 1,
                         "snapshots": [{"index": k, "time": t, "file": "fields_0000kk.h5"}, ...]}

``format_version`` stays 1 for both dimensions: the 3-D layout only adds the ``dim``
attribute and allows (N, 3) ``pos``; everything a version-1 reader uses (pos3 as the XYZ
geometry, (N, 3) vectors, the attributes, the XDMF and index files) is unchanged.  A file
without ``dim`` was written before it existed and is 2-D.  Nothing here stops one
collection from holding both 2-D and 3-D snapshots; keeping a run to one is the caller's job.

The ``.h5`` is written by every rank together, each its slab of the rows
(parsph.io.collective: the space reserved first, ``.tmp`` renamed at the end, a full disk
a WriteError on every rank with no file left behind); the small text files are written
after it, by one process (:func:`write_collection`).  All files are written atomically.
On a restart, writing snapshot ``k`` drops every entry with index >= k from the collection
and the index (their files are overwritten as the run reaches them again; stale ones
beyond are left on disk but no longer referenced).
"""
from __future__ import annotations

import json
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping

import h5py
import numpy as np

from ..parallel.serial import SerialDomain
from .collective import agreed, write_rows
from .state import StateFileError, _err, write_text_atomic

# StateFileError: re-exported for callers that catch it from here
__all__ = ["FORMAT", "FORMAT_VERSION", "INDEX_FORMAT", "write_fields", "write_snapshot",
           "write_collection", "read_index", "snapshot_name", "StateFileError"]

FORMAT = "parsph-fields"
FORMAT_VERSION = 1
INDEX_FORMAT = "parsph-fields-index"
FIELDS_DIR = "fields"
INDEX_FILE = "index.json"
COLLECTION_FILE = "fields.xmf"
XDMF_VERSION = "3.0"
XINCLUDE_NS = "http://www.w3.org/2001/XInclude"
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.+-]*$")
_SNAP_RE = re.compile(r"^fields_(\d{6,})\.h5$")


def snapshot_name(index: int) -> str:
    """Base name (no extension) of snapshot ``index``: ``fields_{index:06d}``."""
    return f"fields_{index:06d}"


def _storable(name: str, arr: np.ndarray) -> np.ndarray:
    """Cast to a dtype that both ParaView XDMF readers understand."""
    k, size = arr.dtype.kind, arr.dtype.itemsize
    if k == "b":
        return arr.astype(np.uint8)
    if k == "f":
        return arr.astype(np.float32) if size < 4 else arr
    if k == "i":
        return arr if size in (1, 4, 8) else arr.astype(np.int32)
    if k == "u":
        if size in (1, 4):
            return arr
        if size == 2:
            return arr.astype(np.int32)
        if arr.size and arr.max() > np.iinfo(np.int64).max:
            raise ValueError(f"field {name!r}: uint64 values do not fit in int64")
        return arr.astype(np.int64)
    raise ValueError(f"field {name!r}: unsupported dtype {arr.dtype}")


def _number_type(dtype: np.dtype) -> tuple[str, int]:
    k, size = dtype.kind, dtype.itemsize
    if k == "f":
        return "Float", size
    if size == 1:
        return ("Char" if k == "i" else "UChar"), 1
    return ("Int" if k == "i" else "UInt"), size


def _prepare(fields: Mapping[str, np.ndarray]) -> tuple[dict[str, np.ndarray], list[str], int,
                                                     int]:
    """Validate and cast ``fields``; return (datasets, vector names, N, dim)."""
    if "pos" not in fields:
        raise ValueError("fields must contain 'pos' (N, 2) or (N, 3)")
    pos = np.asarray(fields["pos"])
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"pos must have shape (N, 2) or (N, 3), got {pos.shape}")
    if pos.dtype.kind != "f" or pos.dtype.itemsize < 4:
        pos = pos.astype(np.float64)
    n, dim = pos.shape
    pos = np.ascontiguousarray(pos)
    if dim == 2:
        pos3 = np.zeros((n, 3), dtype=pos.dtype)
        pos3[:, 0], pos3[:, 2] = pos[:, 0], pos[:, 1]
    else:
        pos3 = pos.copy()
    out = {"pos": pos, "pos3": pos3}
    vectors = []
    for name, value in fields.items():
        if name == "pos":
            continue
        if not isinstance(name, str) or not _NAME_RE.match(name) or name == "pos3":
            raise ValueError(f"bad field name {name!r} (letters, digits, _ . + -; 'pos3' reserved)")
        arr = np.asarray(value)
        if arr.ndim == 1 and arr.shape[0] == n:
            out[name] = np.ascontiguousarray(_storable(name, arr))
        elif arr.ndim == 2 and arr.shape == (n, dim):
            arr = _storable(name, arr)
            if dim == 2:
                padded = np.zeros((n, 3), dtype=arr.dtype)
                padded[:, 0], padded[:, 2] = arr[:, 0], arr[:, 1]
                out[name] = padded
            else:
                out[name] = np.ascontiguousarray(arr)
            vectors.append(name)
        elif arr.ndim == 2 and arr.shape[0] == n and arr.shape[1] in (2, 3):
            raise ValueError(f"field {name!r} has shape {arr.shape}: a {arr.shape[1]}-D vector "
                             f"with {dim}-D pos {pos.shape}; expected ({n}, {dim})")
        else:
            raise ValueError(f"field {name!r} has shape {arr.shape}; "
                             f"expected ({n},) or ({n}, {dim})")
    return out, vectors, n, dim


def _data_item(parent: ET.Element, h5name: str, dsname: str, spec) -> None:
    dtype, shape = spec
    ntype, prec = _number_type(dtype)
    item = ET.SubElement(parent, "DataItem", {
        "Dimensions": " ".join(str(d) for d in shape),
        "NumberType": ntype, "Precision": str(prec), "Format": "HDF"})
    item.text = f"{h5name}:/{dsname}"


def _to_xml(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _snapshot_xmf(base: str, time: float, layout: dict, n: int) -> str:
    root = ET.Element("Xdmf", {"Version": XDMF_VERSION})
    grid = ET.SubElement(ET.SubElement(root, "Domain"), "Grid",
                         {"Name": base, "GridType": "Uniform"})
    ET.SubElement(grid, "Time", {"Value": repr(float(time))})
    ET.SubElement(grid, "Topology", {"TopologyType": "Polyvertex", "NumberOfElements": str(n)})
    geom = ET.SubElement(grid, "Geometry", {"GeometryType": "XYZ"})
    h5name = base + ".h5"
    _data_item(geom, h5name, "pos3", layout["pos3"])
    for name, spec in layout.items():
        if name in ("pos", "pos3"):
            continue
        attr = ET.SubElement(grid, "Attribute", {
            "Name": name, "AttributeType": "Scalar" if len(spec[1]) == 1 else "Vector",
            "Center": "Node"})
        _data_item(attr, h5name, name, spec)
    return _to_xml(root)


def _collection_xmf(entries: list[dict]) -> str:
    root = ET.Element("Xdmf", {"Version": XDMF_VERSION, "xmlns:xi": XINCLUDE_NS})
    coll = ET.SubElement(ET.SubElement(root, "Domain"), "Grid", {
        "Name": "particles", "GridType": "Collection", "CollectionType": "Temporal"})
    for e in entries:
        ET.SubElement(coll, "xi:include", {
            "href": os.path.splitext(e["file"])[0] + ".xmf",
            "xpointer": "xpointer(//Xdmf/Domain/Grid)"})
    return _to_xml(root)


def _scan_snapshots(fields_dir: str) -> list[dict]:
    """Rebuild index entries from the snapshot files on disk (when index.json is missing)."""
    entries = []
    for fname in sorted(os.listdir(fields_dir)):
        m = _SNAP_RE.match(fname)
        if not m or not os.path.exists(os.path.join(fields_dir, fname[:-3] + ".xmf")):
            continue
        try:
            with h5py.File(os.path.join(fields_dir, fname), "r") as f:
                t = float(f.attrs["time"])
        except (OSError, KeyError):
            continue
        entries.append({"index": int(m.group(1)), "time": t, "file": fname})
    return entries


def read_index(out_dir) -> list[dict]:
    """Entries ``{"index", "time", "file"}`` of ``out_dir/fields/index.json``, by index.
    (``file`` is relative to ``out_dir/fields``.)"""
    path = os.path.join(os.fspath(out_dir), FIELDS_DIR, INDEX_FILE)
    if not os.path.isfile(path):
        raise _err(path, "no such file")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _err(path, f"unreadable fields index ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != INDEX_FORMAT:
        raise _err(path, f"not a {INDEX_FORMAT} file")
    if doc.get("format_version") != FORMAT_VERSION:
        raise _err(path, f"unsupported format_version {doc.get('format_version')!r}")
    try:
        entries = [{"index": int(e["index"]), "time": float(e["time"]), "file": str(e["file"])}
                   for e in doc["snapshots"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise _err(path, f"malformed snapshots list ({exc!r})") from None
    return sorted(entries, key=lambda e: e["index"])


def write_snapshot(out_dir, domain, index: int, time: float,
                   fields: Mapping[str, np.ndarray], owned=None) -> dict:
    """Write ``fields_{index:06d}.h5`` of snapshot ``index`` at ``time`` into
    ``out_dir/fields`` (layout in the module docstring) together with the other ranks,
    each passing its arrays (collective); ``owned``: the rows of ``fields`` that are this
    rank's (any numpy index, e.g. ``domain.owned(particles)``; None: all). The rows are
    sorted by ``gid`` when the fields have one (redistributed so that no rank holds more
    than its share), else in rank order. Returns the snapshot's layout, {dataset: (dtype,
    shape)}, the same on every rank, for :func:`write_collection`. A failed write is a
    WriteError on every rank, with no file left behind (parsph.io.collective)."""
    if isinstance(index, bool) or int(index) != index or index < 0:
        raise ValueError(f"index must be a non-negative integer (got {index!r})")
    index = int(index)
    time = float(time)
    if not math.isfinite(time):
        raise ValueError(f"time must be finite (got {time!r})")
    data, vectors, _, dim = agreed(domain, _prepare, fields)
    if "gid" in data:
        data, first, n_total = domain.in_gid_order(data, owned)
    else:
        if owned is not None:
            data = {name: a[owned] for name, a in data.items()}
        n = len(data["pos"])
        first, n_total = domain.row_offset(n), domain.allsum(int(n))
    attrs = {"time": time, "index": np.int64(index), "n_particles": np.int64(n_total),
             "dim": np.int64(dim), "format": FORMAT, "format_version": np.int64(FORMAT_VERSION),
             "vector_fields": np.array(vectors, dtype=h5py.string_dtype())}
    path = os.path.join(os.fspath(out_dir), FIELDS_DIR, snapshot_name(index) + ".h5")
    write_rows(path, domain, data, first, n_total, attrs)
    return {name: (a.dtype, (n_total,) + a.shape[1:]) for name, a in data.items()}


def write_collection(out_dir, index: int, time: float, layout: dict) -> None:
    """After snapshot ``index`` (at ``time``, of `layout`) is in place: its ``.xmf``, and
    the temporal collection ``fields.xmf`` and ``index.json`` rewritten (one process:
    rank 0's job). Snapshots with an index >= ``index`` are dropped from both."""
    fields_dir = os.path.join(os.fspath(out_dir), FIELDS_DIR)
    base = snapshot_name(index)
    n = layout["pos"][1][0]
    write_text_atomic(os.path.join(fields_dir, base + ".xmf"),
                      _snapshot_xmf(base, time, layout, n))
    if os.path.exists(os.path.join(fields_dir, INDEX_FILE)):
        entries = read_index(out_dir)
    else:
        entries = _scan_snapshots(fields_dir)
    entries = [e for e in entries if e["index"] < index]
    entries.append({"index": index, "time": float(time), "file": base + ".h5"})
    doc = {"format": INDEX_FORMAT, "format_version": FORMAT_VERSION, "snapshots": entries}
    write_text_atomic(os.path.join(fields_dir, INDEX_FILE), json.dumps(doc, indent=1) + "\n")
    write_text_atomic(os.path.join(fields_dir, COLLECTION_FILE), _collection_xmf(entries))


def write_fields(out_dir, index: int, time: float, fields: Mapping[str, np.ndarray]) -> None:
    """Write snapshot ``index`` at ``time`` into ``out_dir/fields`` from this process
    alone (layout in the module docstring) and rewrite the temporal collection
    ``fields.xmf`` and ``index.json``."""
    write_collection(out_dir, index, time,
                     write_snapshot(out_dir, SerialDomain(None), index, time, fields))
