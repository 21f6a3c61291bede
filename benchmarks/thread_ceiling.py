"""The machine's own ceiling for numba threads: a compute-only `prange` loop (no memory
traffic, no imbalance) timed on 1 and on 2 threads.

    python benchmarks/thread_ceiling.py

Prints `speed-up on 2 threads:`; 2.00 means the two cores are real cores, so a kernel that
scales worse loses to its own memory traffic, imbalance or serial parts, not to the
machine. Each thread count runs in its own process (numba fixes the pool at start-up).
"""
import os
import subprocess
import sys
import time

import numba
import numpy as np
from numba import prange


@numba.njit(parallel=True, cache=True)
def arithmetic(x, out):
    for i in prange(x.shape[0]):
        s = 0.0
        v = x[i]
        for k in range(2000):
            v = v * 1.0000001 + 1e-9
            s += 1.0 / (v + k)
        out[i] = s


def best_time():
    x = np.random.default_rng(1).random(20000)
    out = np.empty_like(x)
    arithmetic(x, out)
    times = []
    for _ in range(7):
        t0 = time.perf_counter()
        arithmetic(x, out)
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        print(best_time())
        return
    t = {}
    for threads in (1, 2):
        env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
        out = subprocess.run([sys.executable, __file__, "--child"], env=env, check=True,
                             capture_output=True, text=True).stdout
        t[threads] = float(out.split()[-1])
        print(f"{threads} thread(s): {t[threads] * 1e3:.1f} ms")
    print(f"speed-up on 2 threads: {t[1] / t[2]:.2f}")
    print(f"numba {numba.__version__}")


if __name__ == "__main__":
    main()
