"""One HDF5 file written by every rank together (h5py's 'mpio' driver through the Domain),
each rank its contiguous slab of rows: the writer of the checkpoints, the final state and
the field snapshots, so that no rank ever holds more than its share of a file.

A failed write (a full disk, above all) stops every rank alike with WriteError and leaves
no file behind, and no half-written file can look finished:

  1. rank 0 reserves the space of the whole file first (``<name>.tmp.reserve``): a full
     disk fails here, before HDF5 touches any file;
  2. every rank opens ``<name>.tmp`` and creates the datasets (metadata, in HDF5's cache);
  3. rank 0 hands the reserved space over to ``<name>.tmp``, so the rows cannot fail
     for lack of space (a failure half-way through a collective HDF5 write would leave
     HDF5 unable to close the file and the ranks waiting for each other);
  4. every rank writes its rows;
  5. the attributes, in the order given (``complete = 1`` last, after a flush, for the
     formats that have it), and the file is closed;
  6. rank 0 fsyncs the file and renames it onto ``<name>`` (atomic).

Every phase ends with the ranks agreeing on success (`Domain.first_error`) before the
next collective step, so no rank waits in HDF5 for one that gave up; on a failure rank 0
removes ``<name>.tmp`` and its reservation.
"""
from __future__ import annotations

import contextlib
import os

import numpy as np

from .state import WriteError, _fsync_dir, _fsync_path, reserve_space, write_error

__all__ = ["write_rows", "file_bytes", "agreed", "METADATA_RESERVE"]

# Room for HDF5's own metadata besides the data (object headers, the group's heap and
# B-tree, attributes): measured ~12 KB for 13 fields and a 5 KB case. The file keeps the
# size reserved (HDF5 does not truncate a file that is longer than its data), so the
# margin is small: +25 % on a 3,000-particle checkpoint, +0.05 % on a million particles.
METADATA_RESERVE = 64 * 1024


def file_bytes(n_total, rows, attrs) -> int:
    """Disk space to reserve for a file of `n_total` rows laid out like `rows` with the
    attributes `attrs` (the size of the file written)."""
    row = sum(a.dtype.itemsize * int(np.prod(a.shape[1:], dtype=np.int64))
              for a in rows.values())
    attr = sum(len(str(v)) for v in attrs.values())
    return n_total * row + METADATA_RESERVE + 2048 * len(rows) + 2 * attr


def agreed(domain, check, *args):
    """check(*args) on every rank; a ValueError on any rank (the first in rank order) is
    raised on every rank, so that no rank goes on alone into a collective step."""
    result, error = None, None
    try:
        result = check(*args)
    except ValueError as e:
        error = str(e)
    message = domain.first_error(error)
    if message is not None:
        raise ValueError(message)
    return result


def _unlink(*paths):
    for p in paths:
        with contextlib.suppress(OSError):
            os.unlink(p)


def write_rows(path, domain, rows, first_row, n_total, attrs, group=None, complete=False,
               track_order=False) -> None:
    """Write the HDF5 file `path` together with the other ranks (collective: every rank
    calls it with the same `attrs`, `group` and dataset layout).

    `rows` are this rank's rows [first_row, first_row + n) of every dataset of the file
    (n_total rows each, in the root group or in `group`); `attrs` are the file's
    attributes, already storable, written in their order, then ``complete = 1`` if
    `complete`; `track_order`: attributes list in creation order. Phases and guarantees
    in the module docstring."""
    path = os.fspath(path)
    tmp = path + ".tmp"
    reservation = tmp + ".reserve"
    need = file_bytes(n_total, rows, attrs)
    n = len(next(iter(rows.values())))
    # collective transfers need every rank in the call: h5py skips empty selections
    collective = domain.size > 1 and domain.allmin(int(n)) > 0
    opened = {}

    def phase(step, everyone=True):
        error = None
        if everyone or domain.rank == 0:
            try:
                step()
            except (OSError, RuntimeError, ValueError) as e:
                error = str(write_error(path, e))
        message = domain.first_error(error)
        if message is None:
            return
        f = opened.get("file")
        with contextlib.suppress(Exception):
            if f is not None and f.id.valid:
                f.close()
        if domain.rank == 0:
            _unlink(tmp, reservation)
        raise WriteError(message)

    def reserve():
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        reserve_space(reservation, need)

    def create():
        f = opened["file"] = domain.open_h5(tmp, "w", track_order=track_order)
        parent = f.create_group(group) if group else f
        opened["datasets"] = {name: parent.create_dataset(name, shape=(n_total,) + a.shape[1:],
                                                          dtype=a.dtype)
                              for name, a in rows.items()}

    def hand_over():
        _unlink(reservation)
        reserve_space(tmp, need)

    def write():
        for name, a in rows.items():
            dset = opened["datasets"][name]
            if collective:
                with dset.collective:
                    dset[first_row:first_row + n] = a
            elif n:
                dset[first_row:first_row + n] = a

    def finish():
        f = opened["file"]
        for key, value in attrs.items():
            f.attrs[key] = value
        if complete:
            f.flush()
            f.attrs["complete"] = np.int64(1)
        f.close()

    def rename():
        _fsync_path(tmp)
        os.replace(tmp, path)
        _fsync_dir(os.path.dirname(path))

    phase(reserve, everyone=False)
    phase(create)
    phase(hand_over, everyone=False)
    phase(write)
    phase(finish)
    opened.clear()
    phase(rename, everyone=False)
