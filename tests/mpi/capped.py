"""One rank of `parsph ARGS...` under an address-space cap, for tests/test_large_memory.py:

    mpiexec -n P python tests/mpi/capped.py ALLOWANCE REPORT_DIR ARGS...

MPI and parsph's modules are loaded first; the rank's address space then (VmSize) is its
baseline, and RLIMIT_AS is set to the baseline plus ALLOWANCE bytes (0: no cap), so that
every rank gets the same room above what it holds before it touches the case. Each rank
writes REPORT_DIR/rank<R>.json: its baseline and its peak address space (VmPeak)."""
import json
import resource
import sys
from pathlib import Path

from mpi4py import MPI

import parsph.cli
import parsph.simulation  # noqa: F401  (its imports are part of the baseline)


def vm(key):
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(key)


def main():
    allowance, report, argv = int(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:]
    rank = MPI.COMM_WORLD.rank
    baseline = vm("VmSize")
    if allowance:
        resource.setrlimit(resource.RLIMIT_AS, (baseline + allowance, baseline + allowance))
    code = 1
    try:
        sys.argv = ["parsph"] + argv
        code = parsph.cli.main()
    finally:
        report.mkdir(parents=True, exist_ok=True)
        (report / f"rank{rank}.json").write_text(json.dumps(
            {"baseline": baseline, "peak": vm("VmPeak"), "code": code}))
    return code


if __name__ == "__main__":
    sys.exit(main())
