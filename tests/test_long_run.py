"""Robustness: every scheme on (δR-SPH-VEM+-HPDC-VCS-OPS) for 10^4 steps of SPHERIC Test
10 at its own dp = 0.004 m (about 0.84 s of the roll). Measured on the 2-core development
machine: 3 min 32 s on numba's default threads (2), 4 min 55 s on one: marked long, so
`make test-long` runs it and `make test` (CI, 30 minutes for everything) does not.
"""
import math
import time as wallclock
from pathlib import Path

import numpy as np
import pytest

from parsph.config import load_case
from parsph.codes import FLUID, WALL
from parsph.schemes import scheme_label
from parsph.simulation import build_solver

RUNS = Path(__file__).resolve().parents[1] / "runs"

ALL_ON = ['scheme.divergence="vem+"', "scheme.hpdc=true", "scheme.vcs=true",
          'scheme.shifting="ops"']


@pytest.mark.long
def test_all_schemes_spheric10_ten_thousand_steps():
    # δR-SPH-VEM+-HPDC-VCS-OPS on the case file as it is (dp = 0.004 m, 5175 fluid +
    # 2880 wall particles), 10^4 steps (~0.84 s of the roll): no non-finite value, no
    # particle removed, fluid mass exactly conserved, and every scheme active.
    case = load_case(RUNS / "spheric10.toml", ALL_ON)
    assert scheme_label(case) == "δR-SPH-VEM+-HPDC-VCS-OPS"
    s = build_solver(case)
    p = s.p
    fl = p.kind == FLUID
    n_fluid, n_wall = int(fl.sum()), int((p.kind == WALL).sum())
    gid_mass = dict(zip(p.gid[fl].tolist(), p.mass[fl].tolist()))
    mass0 = math.fsum(p.mass[fl])
    t0 = wallclock.perf_counter()
    for _ in range(10_000):
        s.step()
    seconds = wallclock.perf_counter() - t0
    p = s.p
    fl = p.kind == FLUID
    print(f"\nSPHERIC10 all schemes: 10^4 steps, t = {s.time:.4f} s, {seconds:.0f} s wall "
          f"({1e4 / seconds:.1f} steps/s)")
    assert s.step_count == 10_000
    assert s.n_lost == 0 and not s.lost_log
    assert int(fl.sum()) == n_fluid and int((p.kind == WALL).sum()) == n_wall
    for name in ("pos", "vel", "rho", "psi", "p_vcs", "p_vem2"):
        assert np.all(np.isfinite(getattr(p, name))), name
    assert math.fsum(p.mass[fl]) == mass0
    assert dict(zip(p.gid[fl].tolist(), p.mass[fl].tolist())) == gid_mass
    rho = p.rho[fl]
    assert rho.min() > s.d.rho_min and rho.max() < s.d.rho_max
    # the schemes were all doing something
    assert np.abs(p.psi[fl]).max() > 0
    assert np.abs(p.p_vem2[fl]).max() > 0 and np.abs(p.p_vcs[fl]).max() > 0
    assert np.abs(p.shift_ops[fl]).max() > 0 and np.abs(p.acc_vem[fl]).max() > 0
    assert s.time > 0.5
