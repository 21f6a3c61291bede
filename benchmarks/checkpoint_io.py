"""Checkpoint write and read bandwidth against the disk's raw bandwidth.

    python benchmarks/checkpoint_io.py [--sizes 100000 1000000] [--ranks 1 2] [--dir DIR]

For each particle count and rank count, under mpiexec, every rank fills its share of the
particle state fields (the dtypes and shapes of parsph.particles.STATE_FIELDS) and calls
the same `write_checkpoint` / `read_checkpoint` a run uses (collective h5py 'mpio' file,
checksums, fsync and rename included); the best of --repeat trials is reported. The raw
bandwidth is `dd if=/dev/zero bs=4M conv=fsync` of the same number of bytes in the same
directory, measured in the same invocation.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

WORKER = r'''
import sys, time, os
import numpy as np
from parsph.parallel import make_domain
from parsph.particles import STATE_FIELDS
from parsph.io.checkpoint import write_checkpoint, read_checkpoint
n_total, path, repeat = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
dom = make_domain()
lo, hi = n_total * dom.rank // dom.size, n_total * (dom.rank + 1) // dom.size
rng = np.random.default_rng(dom.rank)
fields = {}
for name, (dtype, shape) in STATE_FIELDS.items():
    a = rng.normal(size=(hi - lo,) + shape)
    fields[name] = (np.arange(lo, hi) if name == "gid" else a).astype(dtype)
nbytes = dom.allsum(sum(a.nbytes for a in fields.values()))
best_w = best_r = float("inf")
for _ in range(repeat):
    dom.barrier(); t0 = time.perf_counter()
    write_checkpoint(path, dom, fields, {"time": 0.0})
    dom.barrier(); best_w = min(best_w, time.perf_counter() - t0)
    os.system("sync") if dom.rank == 0 else None
    dom.barrier(); t0 = time.perf_counter()
    rows, _ = read_checkpoint(path, dom)
    dom.barrier(); best_r = min(best_r, time.perf_counter() - t0)
    assert len(rows["gid"]) == hi - lo
if dom.rank == 0:
    print(f"RESULT {nbytes} {best_w} {best_r} {dom.size}", flush=True)
'''


def raw_bandwidth(directory, nbytes):
    """MB/s of dd writing nbytes with an fsync at the end."""
    target = Path(directory) / "dd.bin"
    count = max(1, nbytes // (4 << 20))
    res = subprocess.run(["dd", "if=/dev/zero", f"of={target}", "bs=4M", f"count={count}",
                          "conv=fsync"], capture_output=True, text=True, check=True)
    target.unlink()
    m = re.search(r"copied, ([\d.]+) s", res.stderr)
    return count * (4 << 20) / float(m.group(1)) / 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", default=None, help="where to write (default: a temporary "
                    "directory under the working directory's filesystem)")
    args = ap.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="ckpt-bench-", dir=args.dir or "."))
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_MCA_rmaps_base_oversubscribe="1",
               OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    mpiexec = shutil.which("mpiexec") or "mpiexec"
    try:
        print(f"{'particles':>10s} {'ranks':>5s} {'MB':>8s} {'B/particle':>10s} "
              f"{'write s':>8s} {'write MB/s':>10s} {'read s':>7s} {'read MB/s':>9s} "
              f"{'raw MB/s':>8s} {'write/raw':>9s}")
        for n in args.sizes:
            for ranks in args.ranks:
                path = workdir / f"ckpt_{n}_{ranks}.h5"
                res = subprocess.run([mpiexec, "-n", str(ranks), sys.executable, "-m",
                                      "mpi4py", "-c", WORKER, str(n), str(path),
                                      str(args.repeat)], capture_output=True, text=True,
                                     env=env, timeout=900)
                line = next((x for x in res.stdout.splitlines() if x.startswith("RESULT")),
                            None)
                if line is None:
                    sys.exit(f"worker failed:\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}")
                nbytes, tw, tr, size = line.split()[1:]
                nbytes, tw, tr = int(nbytes), float(tw), float(tr)
                assert int(size) == ranks
                raw = raw_bandwidth(workdir, nbytes)
                path.unlink()
                print(f"{n:10d} {ranks:5d} {nbytes / 1e6:8.1f} {nbytes / n:10.1f} "
                      f"{tw:8.3f} {nbytes / tw / 1e6:10.1f} {tr:7.3f} {nbytes / tr / 1e6:9.1f} "
                      f"{raw:8.1f} {nbytes / tw / 1e6 / raw:9.2f}", flush=True)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
