"""What a dimension-generic pair loop costs in 2-D ("one kernel source for both
dimensions"): the same pair loop written four ways, timed in one run, ratios to the
explicit x/z form that parsph's kernels use today.

    NUMBA_NUM_THREADS=1 python benchmarks/dimension_generic.py [--particles N] [--repeats R]

The loop is shaped like the fluid interaction (a Wendland-like radial factor, a velocity
difference projected on the separation), over a fixed neighbour list of 44 neighbours per
particle:

- explicit x/z: two named components, as in parsph/kernels today;
- runtime D: components in `for d in range(pos.shape[1])` loops, accumulator array;
- compile-time D, array: D a constant captured when the kernel is built, accumulator array;
- compile-time D, scalars: x, y, z scalars with `if D == 3` for the y terms, which the
  compiler removes for D = 2 (y = 0 adds exactly 0.0, so the 2-D results are bit-identical
  to the explicit form; checked below).

Prints the best-of-R time per call and the ratio to the explicit form.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
from numba import njit

NEIGHBOURS = 44


@njit
def explicit_xz(pos, vel, nb_start, nb_index, out, support2):
    for i in range(pos.shape[0]):
        ax = 0.0
        az = 0.0
        for k in range(nb_start[i], nb_start[i + 1]):
            j = nb_index[k]
            dx = pos[i, 0] - pos[j, 0]
            dz = pos[i, 1] - pos[j, 1]
            r2 = dx * dx + dz * dz
            if r2 > support2 or r2 < 1e-18:
                continue
            q = 1.0 - math.sqrt(r2)
            f = q * q * q
            dvx = vel[i, 0] - vel[j, 0]
            dvz = vel[i, 1] - vel[j, 1]
            dot = dvx * dx + dvz * dz
            ax += f * (dot * dx - dvx)
            az += f * (dot * dz - dvz)
        out[i, 0] = ax
        out[i, 1] = az


def array_accumulator(dim):
    """The loop over components with an accumulator array; `dim` a constant captured at
    compile time, or 0: read from pos.shape[1] at run time."""
    size = dim or 3

    @njit
    def pair_loop(pos, vel, nb_start, nb_index, out, support2):
        components = dim if dim else pos.shape[1]
        for i in range(pos.shape[0]):
            acc = np.zeros(size)
            for k in range(nb_start[i], nb_start[i + 1]):
                j = nb_index[k]
                r2 = 0.0
                for d in range(components):
                    x = pos[i, d] - pos[j, d]
                    r2 += x * x
                if r2 > support2 or r2 < 1e-18:
                    continue
                q = 1.0 - math.sqrt(r2)
                f = q * q * q
                dot = 0.0
                for d in range(components):
                    dot += (vel[i, d] - vel[j, d]) * (pos[i, d] - pos[j, d])
                for d in range(components):
                    acc[d] += f * (dot * (pos[i, d] - pos[j, d]) - (vel[i, d] - vel[j, d]))
            for d in range(components):
                out[i, d] = acc[d]
    return pair_loop


def compile_time_scalars(dim):
    vertical = dim - 1

    @njit
    def pair_loop(pos, vel, nb_start, nb_index, out, support2):
        for i in range(pos.shape[0]):
            ax = 0.0
            ay = 0.0
            az = 0.0
            for k in range(nb_start[i], nb_start[i + 1]):
                j = nb_index[k]
                dx = pos[i, 0] - pos[j, 0]
                dz = pos[i, vertical] - pos[j, vertical]
                dy = pos[i, 1] - pos[j, 1] if dim == 3 else 0.0
                r2 = dx * dx + dy * dy + dz * dz
                if r2 > support2 or r2 < 1e-18:
                    continue
                q = 1.0 - math.sqrt(r2)
                f = q * q * q
                dvx = vel[i, 0] - vel[j, 0]
                dvz = vel[i, vertical] - vel[j, vertical]
                dvy = vel[i, 1] - vel[j, 1] if dim == 3 else 0.0
                dot = dvx * dx + dvy * dy + dvz * dz
                ax += f * (dot * dx - dvx)
                ay += f * (dot * dy - dvy)
                az += f * (dot * dz - dvz)
            out[i, 0] = ax
            out[i, vertical] = az
            if dim == 3:
                out[i, 1] = ay
    return pair_loop


def best_time(kernel, args, repeats):
    kernel(*args)                       # compile
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(10):
            kernel(*args)
        best = min(best, (time.perf_counter() - t0) / 10)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=8000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.particles
    # a strip of particles, neighbours within +-60 in index order: most pairs in support
    pos = np.stack([np.linspace(0.0, 1.0, n), 0.01 * rng.random(n)], axis=1)
    vel = rng.random((n, 2))
    nb_start = np.arange(0, (n + 1) * NEIGHBOURS, NEIGHBOURS)
    nb_index = (np.repeat(np.arange(n), NEIGHBOURS) + rng.integers(-60, 60, n * NEIGHBOURS)) % n
    kernels = {"explicit x/z": explicit_xz, "runtime D": array_accumulator(0),
               "compile-time D, array": array_accumulator(2),
               "compile-time D, scalars": compile_time_scalars(2)}
    reference = np.zeros((n, 2))
    explicit_xz(pos, vel, nb_start, nb_index, reference, 1.0)
    base = None
    print(f"{n} particles, {NEIGHBOURS} neighbours each, 2-D, best of {args.repeats}")
    for name, kernel in kernels.items():
        out = np.zeros((n, 2))
        seconds = best_time(kernel, (pos, vel, nb_start, nb_index, out, 1.0), args.repeats)
        base = base or seconds
        same = "bit-identical" if np.array_equal(out, reference) else \
            f"max rel. difference {np.max(np.abs(out - reference)) / np.max(np.abs(reference)):.1e}"
        print(f"{name:26s} {seconds * 1e3:7.2f} ms  {seconds / base:5.2f} x  ({same})")


if __name__ == "__main__":
    main()
