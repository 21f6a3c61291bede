"""The peak memory of one rank of a run, estimated from the particle counts
(parsph.counting) before anything is built; the memory this machine has for each rank;
and the refusal of a case that cannot fit (limits.check_memory).

What the code does, which the model follows (parsph.simulation.build_solver): each of P
ranks builds 1/P of the initial particles' global ids (parsph.lattice, n_built = N / P
rounded up), a restart reads as many rows of its checkpoint; the first sort cuts the
cell grid into the ranks' boxes and migrates every particle to its owner; then each rank
steps its share and a halo. No term grows with N at fixed N / P. Per rank, in bytes, D
the dimension:

    set-up   = BASE_SETUP + BUILT[D] n_built
    stepping = BASE_STEP + (FIELDS[D] + ENTRY E) n_local

E: neighbour-list entries per particle, taken as the lattice points within the list's
radius (2 + scheme.skin) h of a lattice point (an upper bound: walls and the free surface
have fewer; measured 0.81-0.83 of it in the 3-D dam break, 0.96-0.97 in 2-D Test 10).
n_share: the largest rank's owned particles, N / P times (1 + wall fraction), at most
what a box of a balanced work share could hold (walls are cheap work, PARTICLE_WORK, so
a box holding more walls holds more particles; the largest rank of the 3-D dam break, 46 %
walls, owns 1.22 (2 ranks), 1.23 (4) and 1.41 (8) times N / P; the model says 1.46).
n_local adds the halo: one cell layer, (2 + skin) hdp particle rows, on each face the
bisection cut (one per level, at most 2 D) of a box holding n_share particles as a cube.

The address space (what RLIMIT_AS, `ulimit -v`, limits) is larger than the resident set:
numpy's zero-filled arrays hold address space before they hold memory, and each numba
thread reserves its stack and a malloc arena. With t threads:

    set-up   = VM_BASE + VM_THREAD t (+ VM_MPI if P > 1) + VM_BUILT[D] n_built
    stepping = VM_BASE + VM_THREAD t (+ VM_MPI if P > 1) + (FIELDS[D] + ENTRY E) n_local

Measured here (2026-12-25, numba 0.68.1, numpy 2.4.6, Open MPI 4.1.4; kernels loaded
from numba's cache) with `python benchmarks/setup_memory.py CASE --dp DP --steps 2
--no-warm-up` (one rank, two numba threads) and `NUMBA_NUM_THREADS=1
scripts/mpirun-graceful -n P python -m mpi4py benchmarks/setup_memory.py CASE --dp DP
--steps 2 --no-warm-up` (`--steps 1` at P = 4 and 8), on the 3-D dam break
(runs/dambreak3d.toml, hdp 1.5) at dp = 0.04, 0.015, 0.012 m (43,656, 418,279, 717,324
particles; hdp 2.0 with 4 wall layers at 0.012 m: 833,316) and SPHERIC Test 10
(runs/spheric10.toml, hdp 2.0) at dp = 0.004, 0.001, 0.0007 m (8,055, 95,028, 187,198;
hdp 1.5 at 0.0007 m), on P = 1, 2, 4, 8 (3-D) and 1, 2, 4 (2-D) ranks; VmHWM / VmPeak in
MiB (2^20 B); docs/performance.md has the table:

    stepping, one rank: 3-D 233 / 622 / 942 MiB (101.8 list entries per particle at
    0.012 m), hdp 2.0 1,520 (245.1); 2-D 199 / 264 / 333 (53.9), hdp 1.5 315 (27.2):
    slopes 1,122 B (3-D) and 785 B (2-D) per particle, intercepts 175-196 MiB: 195 MiB,
    4.0 B per list entry (uint32; 2-D hdp 2.0 against 1.5). FIELDS = (peak - 195 MiB)
    / N - 4 x entries at the largest sizes: 685 / 687 B (3-D, hdp 1.5 / 2.0), 557 / 563 B
    (2-D, hdp 2.0 / 1.5): 687 and 563 B. BASE_STEP = 217 MiB: the 195 and the 22 MiB a
    `parsph run` adds (its outputs; Test 10 at 1 mm: 286 MiB against the benchmark's 264).
    set-up, one rank (the whole case built, before the distributed set-up the figure of
    every rank): 3-D 325-330 MiB at 0.012 m, 2-D 206 MiB at 0.0007 m: BUILT = 223 B
    (3-D), 176 B (2-D) per particle built over BASE_SETUP = 175 MiB (the 2-rank fit's
    intercept: kernels not loaded). With the distributed set-up (benchmarks/
    setup_memory.py, 3-D dam break at 0.012 m, 717,324 particles): 259 MiB on one rank,
    204 / 220 MiB on 2 (358,662 built each), 190-197 MiB on 4 (179,331), where every
    rank held 325-451 MiB before; 213-492 B per particle built over the 113 MiB baseline,
    a fixed ~58 MiB (the kernels the walls' placing loads) and 129 B per particle: the
    223 B bound holds.
    address space (one rank, NUMBA_NUM_THREADS=1 and 2): one thread 400 (2-D) / 464
    MiB (3-D) at the smallest sizes, two threads 511 / 559: VM_THREAD = 110 MiB, VM_BASE
    = 320 MiB; set-up VmPeak 708 B (3-D), 535 B (2-D) per particle built when one rank
    built the whole case (VM_BUILT; with 1/P built: 955 MiB on one rank, 708-742 on 2,
    687-720 on 4, under the bound); Open MPI maps 122-214 MiB more at 2-8 ranks (VM_MPI
    = 220 MiB).

Against these runs the estimate is 1.01-1.20 of the measured peaks (1.08 and 1.07 of the
largest one-rank ones, 1.20 for the largest rank of the 2-rank dam break: the share
bound; 1.01 at 8 ranks), which lack the 22 MiB of a run's outputs. Not counted: the
first run after an install or a code change compiles the kernels and holds 125-135 MiB
more (2-D 334 against 199 MiB, 3-D 358 against 233, with an empty numba cache).

Memory available per rank: the smallest of MemAvailable (/proc/meminfo) and what the
cgroup limit leaves (v2 memory.max - memory.current, v1 memory.limit_in_bytes -
memory.usage_in_bytes, over the cgroup and its ancestors), shared by the ranks on the
node, plus what this rank holds already (the estimate counts its baseline); and, per
process, RLIMIT_AS against the address-space estimate. No MPI here: the caller passes the
rank counts (simulation.check_memory: the ranks sharing the node; `parsph info --ranks
P`: P ranks on this machine).
"""
from __future__ import annotations

import math
import resource
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .schema import Case, CaseError, case_dim
from .counting import ParticleCounts
from .parallel.decomposition import PARTICLE_WORK

MIB = 2 ** 20

BASE_SETUP = 175 * MIB        # a rank before the kernels are loaded: interpreter, numpy, h5py
BASE_STEP = 217 * MIB         # ... the kernels loaded from numba's cache; a run's outputs
BUILT = {2: 176, 3: 223}      # B per particle a rank builds at set-up (1/P of N)
FIELDS = {2: 563, 3: 687}     # B per local particle while stepping, the list apart
ENTRY = 4                     # B per neighbour-list entry (uint32)

VM_BASE = 320 * MIB           # address space of a rank, kernels loaded, no numba thread
VM_THREAD = 110 * MIB         # per numba thread: its stack and its malloc arena
VM_MPI = 220 * MIB            # Open MPI's mappings (shared-memory transport) at 2-8 ranks
VM_BUILT = {2: 535, 3: 708}   # B of address space per particle built at set-up

IMBALANCE = 1.05              # (parallel.rebalance_threshold's default) for the work bound


@dataclass(frozen=True)
class Estimate:
    ranks: int
    n_share: int        # the largest rank's owned particles
    n_local: int        # ... with its halo
    setup: int          # resident bytes per rank, peak of the set-up
    stepping: int       # resident bytes per rank, peak while stepping
    setup_vm: int       # address space per rank at set-up
    stepping_vm: int    # address space per rank while stepping

    @property
    def peak(self) -> int:
        return max(self.setup, self.stepping)

    @property
    def peak_vm(self) -> int:
        return max(self.setup_vm, self.stepping_vm)


@dataclass(frozen=True)
class Available:
    resident: int       # bytes this rank may hold at its peak
    source: str         # what sets it, e.g. "MemAvailable / 2 ranks"
    address: int | None  # RLIMIT_AS of the process (None: unlimited)


def lattice_neighbours(radius: float, dim: int) -> int:
    """Points of the unit lattice within `radius` of a lattice point, itself excluded."""
    r = int(math.floor(radius))
    sq = np.arange(-r, r + 1) ** 2
    d2 = sq[:, None] + sq[None, :]
    if dim == 3:     # per plane: how many of the squared 2-D distances fit
        d2 = np.sort(d2.ravel())
        return int(np.searchsorted(d2, radius * radius - sq, side="right").sum()) - 1
    return int((d2 <= radius * radius).sum()) - 1


def largest_share(counts: ParticleCounts, dim: int, ranks: int) -> int:
    """The owned particles of the largest rank (see the module docstring)."""
    if ranks == 1:
        return counts.total
    wf, ww = PARTICLE_WORK[dim]
    target = IMBALANCE * (wf * counts.fluid + ww * counts.wall) / ranks
    walls = min(counts.wall, target / ww)
    work_bound = walls + min(counts.fluid, (target - walls * ww) / wf)
    empirical = counts.total / ranks * (1 + counts.wall / counts.total)
    return int(math.ceil(min(counts.total, work_bound, empirical)))


def halo(n_share: int, dim: int, ranks: int, rows: float) -> int:
    """Halo particles of a box of n_share particles: `rows` particle rows on each face
    the bisection cut (one per level, at most 2 D), the box taken as a cube."""
    if ranks == 1:
        return 0
    faces = min(2 * dim, math.ceil(math.log2(ranks)))
    return int(math.ceil(faces * rows * n_share ** ((dim - 1) / dim)))


def estimate(case: Case, counts: ParticleCounts, ranks: int, threads: int = 1) -> Estimate:
    """Peak bytes per rank of `case` on `ranks` ranks with `threads` numba threads each."""
    dim = case_dim(case)
    n = counts.total
    reach = (2.0 + case.scheme.skin) * case.particles.hdp    # list radius in dp
    per_local = FIELDS[dim] + ENTRY * lattice_neighbours(reach, dim)
    share = largest_share(counts, dim, ranks)
    local = min(n, share + halo(share, dim, ranks, reach))
    built = -(-n // ranks)
    vm = VM_BASE + VM_THREAD * threads + (VM_MPI if ranks > 1 else 0)
    return Estimate(ranks=ranks, n_share=share, n_local=local,
                    setup=BASE_SETUP + BUILT[dim] * built,
                    stepping=BASE_STEP + per_local * local,
                    setup_vm=vm + VM_BUILT[dim] * built, stepping_vm=vm + per_local * local)


# --------------------------------------------------------------------------------------
# what the machine has
# --------------------------------------------------------------------------------------

def _read_int(path: Path):
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None     # "max" (v2): no limit


def _proc_kib(path, key) -> int | None:
    """The `key:  N kB` line of a /proc file, in bytes (None where it is missing)."""
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def meminfo_available(path="/proc/meminfo") -> int | None:
    return _proc_kib(path, "MemAvailable")


def cgroup_left(proc_cgroup="/proc/self/cgroup", root="/sys/fs/cgroup"):
    """(bytes, name of the limit) that the tightest memory limit of this process's
    cgroup or of an ancestor still leaves; None without a limit. v2 (memory.max) and v1
    (memory.limit_in_bytes); a cgroup namespace (path "/") reads the mount's root."""
    try:
        lines = Path(proc_cgroup).read_text().splitlines()
    except OSError:
        return None
    root, best = Path(root), None
    for line in lines:
        _, controllers, path = line.split(":", 2)
        if controllers == "":
            mounts, files = (root, root / "unified"), ("memory.max", "memory.current")
        elif "memory" in controllers.split(","):
            mounts = (root / "memory", root / controllers)
            files = ("memory.limit_in_bytes", "memory.usage_in_bytes")
        else:
            continue
        parts = [p for p in path.split("/") if p]
        for mount in mounts:
            for k in range(len(parts), -1, -1):
                d = mount.joinpath(*parts[:k])
                limit = _read_int(d / files[0])
                if limit is None or limit >= 2 ** 60:      # v1 writes "no limit" as ~2^63
                    continue
                left = max(limit - (_read_int(d / files[1]) or 0), 0)
                if best is None or left < best[0]:
                    best = (left, f"cgroup {files[0]}")
    return best


def own_resident(path="/proc/self/status") -> int:
    """This process's resident set (VmRSS) in bytes (0 where /proc is missing)."""
    return _proc_kib(path, "VmRSS") or 0


def available(ranks_on_node: int, meminfo=None, cgroup=None, own=None,
              address_limit=None) -> Available:
    """What one rank may hold at its peak, `ranks_on_node` ranks sharing this node.
    The keyword arguments replace what would be read (for tests): meminfo bytes, cgroup
    (bytes, name) or False, own resident bytes, address_limit bytes (0: unlimited)."""
    k = max(1, int(ranks_on_node))
    own = own_resident() if own is None else own
    meminfo = meminfo_available() if meminfo is None else meminfo
    cgroup = cgroup_left() if cgroup is None else (cgroup or None)
    ranks = f"{k} rank{'s' if k > 1 else ''}"
    limits = []
    if meminfo is not None:
        limits.append((own + meminfo // k, f"MemAvailable / {ranks}"))
    if cgroup is not None:
        limits.append((own + cgroup[0] // k, f"{cgroup[1]} / {ranks}"))
    resident, source = min(limits) if limits else (2 ** 63, "no limit known")
    if address_limit is None:
        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        address_limit = 0 if soft == resource.RLIM_INFINITY else soft
    return Available(resident, source, address_limit or None)


# --------------------------------------------------------------------------------------
# the verdict
# --------------------------------------------------------------------------------------

def format_bytes(b: float) -> str:
    """Decimal units (1 GB = 1e9 B), three significant figures."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b / 1e3:.3g} kB"


def format_count(n: int) -> str:
    """12,345,678 below 1e8, 5.59e9 above."""
    if n < 1e8:
        return f"{n:,}"
    mantissa, exponent = f"{n:.2e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def shortfall(case: Case, counts: ParticleCounts, est: Estimate, avail: Available):
    """The one-line reason the case does not fit, or None."""
    ranks = f"{est.ranks} rank{'s' if est.ranks > 1 else ''}"
    what = (f"particles.dp = {case.particles.dp:g} m: {format_count(counts.total)} "
            f"particles ({format_count(counts.fluid)} fluid, {format_count(counts.wall)} "
            f"wall)")
    if est.peak > avail.resident:
        phase = "at set-up" if est.setup >= est.stepping else "while stepping"
        advice = "more ranks on more nodes"
        return (f"{what} need about {format_bytes(est.peak)} per rank {phase} on {ranks}; "
                f"this machine has {format_bytes(avail.resident)} available per rank "
                f"({avail.source}); use a coarser particles.dp or {advice} "
                f"(limits.check_memory = false skips this check)")
    if avail.address is not None and est.peak_vm > avail.address:
        phase = "at set-up" if est.setup_vm >= est.stepping_vm else "while stepping"
        return (f"{what} need about {format_bytes(est.peak_vm)} of address space per rank "
                f"{phase} on {ranks}; this process may have {format_bytes(avail.address)} "
                f"(RLIMIT_AS, ulimit -v); use a coarser particles.dp or raise the limit "
                f"(limits.check_memory = false skips this check)")
    return None


def check_fits(case: Case, counts: ParticleCounts, est: Estimate, avail: Available) -> None:
    """CaseError (one line: the counts, the estimate, the memory available) when the case
    cannot fit."""
    reason = shortfall(case, counts, est, avail)
    if reason is not None:
        raise CaseError(reason)
