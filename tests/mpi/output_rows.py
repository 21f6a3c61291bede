"""Driver for tests/test_collective_output.py (run under mpiexec): what each rank hands to
HDF5 and allocates while a run writes its field snapshots and final.h5.

    python -m mpi4py tests/mpi/output_rows.py CASE OUT RECORDS SECTION.KEY=VALUE ...

Runs CASE into OUT with the overrides. Every write into an HDF5 dataset is recorded (file,
dataset, rows of the array written), and the bytes newly allocated (tracemalloc's peak,
numpy arrays included) while each snapshot and final.h5 are written. Each rank writes
RECORDS/rank-<r>.json: {"rank", "size", "writes": [[file, dataset, rows], ...],
"peaks": {file: bytes}}.
"""
import json
import os
import sys
import tracemalloc

import h5py
import numpy as np

from parsph import simulation
from parsph.config import load_case

case_path, out, records, overrides = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
writes, peaks = [], {}
h5_setitem = h5py.Dataset.__setitem__


def recording_setitem(self, key, value):
    rows = int(np.shape(value)[0]) if np.ndim(value) else 1
    writes.append([os.path.basename(self.file.filename), self.name, rows])
    return h5_setitem(self, key, value)


def traced(fn, name_of):
    def wrapper(*args, **kw):
        tracemalloc.start()
        try:
            return fn(*args, **kw)
        finally:
            peaks[name_of(args)] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    return wrapper


h5py.Dataset.__setitem__ = recording_setitem
simulation.write_snapshot = traced(simulation.write_snapshot, lambda a: f"fields_{a[2]:06d}.h5")
simulation.write_state = traced(simulation.write_state, lambda a: os.path.basename(a[0]))
run = simulation.Run(load_case(case_path, overrides), out, echo=False)
run.run()
dom = run.solver.domain
with open(os.path.join(records, f"rank-{dom.rank}.json"), "w") as f:
    json.dump({"rank": dom.rank, "size": dom.size, "writes": writes, "peaks": peaks}, f)
