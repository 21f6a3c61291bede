"""The software and CPU a run computes with, recorded in its log, time series, checkpoints
and final state, and compared on restart.

A restart is exact (docs/design.md property 3) only with the arithmetic of the run it
continues: numba and llvmlite compile the kernels for the host CPU, and numpy's
element-wise functions choose their SIMD code on it, so another version of either, or
another CPU, may change the last bits of a step, and chaotic sloshing makes them grow. A
continuation on a different stack is still a valid run, but not the uninterrupted one bit for
bit; the restart says so in its log (`differences`).
"""
from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version

# the packages whose arithmetic or file format a run's bits depend on
PACKAGES = ("numpy", "numba", "llvmlite", "h5py", "mpi4py")


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def software_stack() -> dict:
    """{python, numpy, numba, llvmlite, h5py, mpi4py: version; hdf5: the HDF5 h5py links;
    numba_cpu: the CPU numba compiles for (NUMBA_CPU_NAME or the host's); cpu: its model}."""
    import h5py
    import llvmlite.binding

    stack = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            stack[name] = version(name)
        except PackageNotFoundError:
            stack[name] = "absent"
    stack["hdf5"] = h5py.version.hdf5_version
    stack["numba_cpu"] = os.environ.get("NUMBA_CPU_NAME") or llvmlite.binding.get_host_cpu_name()
    stack["cpu"] = _cpu_model()
    return stack


def describe(stack: dict) -> str:
    """One log line: 'python 3.11.7, numpy 2.4.6, ... ; kernels for znver5 on AMD EPYC'."""
    packages = ", ".join(f"{k} {stack[k]}" for k in ("python", *PACKAGES, "hdf5") if k in stack)
    return f"{packages}; kernels compiled for {stack.get('numba_cpu')} on {stack.get('cpu')}"


def differences(recorded: dict | None, current: dict) -> list[str]:
    """What differs between the stack a checkpoint recorded and this one, as
    'numba 0.67.0 -> 0.68.1' items (empty when they agree)."""
    if not recorded:
        return []
    return [f"{k} {recorded.get(k, '?')} -> {current[k]}" for k in current
            if recorded.get(k) != current[k]]


def rank_differences(stacks: list[dict]) -> list[str]:
    """One line for each rank whose stack is not rank 0's (the run records rank 0's)."""
    return [f"rank {rank} computes with other software or another CPU than rank 0 "
            f"({'; '.join(differences(stacks[0], stack))})"
            for rank, stack in enumerate(stacks) if stack != stacks[0]]
