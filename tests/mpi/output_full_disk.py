"""Driver for tests/test_collective_output.py (run under mpiexec): the collective snapshot
and final-state writers on a disk that fills.

    python -m mpi4py tests/mpi/output_full_disk.py DISK COPY

In DISK (a small file system of its own): snapshot 0 written as a run writes it (the .h5
by every rank, then rank 0's text files), index.json copied to COPY; then the disk filled
to half a snapshot's room, and snapshot 1 and final.h5 written: each rank prints one line
per write, `rank R: <what>: WriteError: <message>` (or `... written` if it was not
refused), all printed by rank 0; the caller checks what is on the disk.
"""
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from parsph.io.fields import write_collection, write_snapshot
from parsph.io.state import WriteError, write_state
from parsph.parallel import make_domain
from parsph.simulation import on_root

disk, copy = Path(sys.argv[1]), Path(sys.argv[2])
out = disk / "out"
dom = make_domain()
n_total = 40_000
rng = np.random.default_rng(7)                       # the same on every rank
gid = rng.permutation(n_total)
mine = gid[dom.rank * n_total // dom.size:(dom.rank + 1) * n_total // dom.size]
rows = {"pos": np.column_stack([mine * 1e-3, mine * 2e-3]), "vel": np.zeros((len(mine), 2)),
        "rho": 1000.0 + mine, "gid": mine, "kind": (mine % 2).astype(np.int8)}


def snapshot(index):
    layout = write_snapshot(out, dom, index, 0.1 * index, rows)
    on_root(dom, lambda: write_collection(out, index, 0.1 * index, layout))


snapshot(0)
size = os.path.getsize(out / "fields" / "fields_000000.h5")
if dom.rank == 0:
    shutil.copy(out / "fields" / "index.json", copy)
    st = os.statvfs(disk)
    fd = os.open(disk / "filler", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        os.posix_fallocate(fd, 0, st.f_bavail * st.f_frsize - size // 2)
    finally:
        os.close(fd)
dom.barrier()
lines = []
for what, write in [("snapshot", lambda: snapshot(1)),
                    ("final", lambda: write_state(out / "final.h5", rows, {"time": 0.1},
                                                  domain=dom))]:
    try:
        write()
        lines.append(f"rank {dom.rank}: {what}: written")
    except WriteError as e:
        lines.append(f"rank {dom.rank}: {what}: WriteError: {e}")
for rank_lines in dom.allgather(lines):
    if dom.rank == 0:
        print("\n".join(rank_lines), flush=True)
