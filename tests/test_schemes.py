"""Each enhanced scheme does its job: runs that differ only in the scheme under test
(docs/theory.md §5-§8, §12; docs/benchmarks.md §2). The all-schemes robustness run (10^4
steps of SPHERIC Test 10) is in tests/test_long_run.py.

Cases: the circular tank of docs/benchmarks.md §2 (runs/circular_tank.toml, R = 0.15 m, swayed
near resonance) at dp = 0.01 m (324 fluid particles, ~12 200 steps for 2 s); a coarse
dam break for the OPS surface projection. Every simulation runs once (module-scoped cache) and the tests
compare time averages over the second half of the run, after the start-up transient
(the lattice settling into the gaps left along the curved wall).

Budget, measured on the 2-core development machine (otherwise idle): the six
circular-tank runs 24-30 s each on one thread (2 min 45 s for tests 1-4), the dam break
2 s.
The numbers quoted in the comments were measured with parsph 0.1.0 (commit 0f71495 plus
the working-tree changes of 2026-12-14) at the settings used here.
"""
from __future__ import annotations

import time as wallclock
from pathlib import Path

import numba
import numpy as np
import pytest

from parsph.analysis import open_run
from parsph.config import load_case
from parsph.codes import FLUID
from parsph.schemes import scheme_label
from parsph.simulation import Run, build_solver

RUNS = Path(__file__).resolve().parents[1] / "runs"
CIRCULAR = RUNS / "circular_tank.toml"

DP_C = 0.01        # circular tank resolution [m]
T_C = 2.0          # circular tank run length [s]

VEM_HPDC = ['scheme.divergence="vem"', "scheme.hpdc=true"]
VEMP_HPDC = ['scheme.divergence="vem+"', "scheme.hpdc=true"]
VARIANTS = {
    "δR-SPH": [],
    "δR-SPH-VEM-HPDC": VEM_HPDC,
    "δR-SPH-VEM+-HPDC": VEMP_HPDC,
    "δR-SPH-VCS": ["scheme.vcs=true"],
    "δR-SPH-OPS": ['scheme.shifting="ops"'],
    "δR-SPH-VCS-OPS": ["scheme.vcs=true", 'scheme.shifting="ops"'],
}


@pytest.fixture
def one_thread():
    """Run on one numba thread: these runs have ~750 particles, too few to gain from
    threads, and on a busy machine the thread barriers cost more than they save."""
    n = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(n)


@pytest.fixture(scope="module")
def circular(tmp_path_factory):
    """circular(label) -> (case, Dataset, wall seconds): the circular tank at dp = 0.01 m
    for 2 s with the named scheme combination, run once per module (on one thread)."""
    cache = {}

    def get(label):
        if label not in cache:
            threads = numba.get_num_threads()
            numba.set_num_threads(1)
            try:
                cache[label] = run_circular(label)
            finally:
                numba.set_num_threads(threads)
        return cache[label]

    def run_circular(label):
        case = load_case(CIRCULAR, [f"particles.dp={DP_C}", f"time.t_end={T_C}",
                                    "output.fields_every=0.0",
                                    "output.progress_every=1e9", *VARIANTS[label]])
        assert scheme_label(case) == label
        out = tmp_path_factory.mktemp("circular")
        t0 = wallclock.perf_counter()
        Run(case, out, echo=False).run()
        seconds = wallclock.perf_counter() - t0
        ds = open_run(out)
        print(f"\n{label}: {int(ds.step.values[-1])} steps in {seconds:.1f} s")
        return case, ds, seconds

    return get


def second_half(ds, name):
    t = ds.time.values
    m = t >= 0.5 * t[-1]
    return ds[name].values[m]


def late_mean(ds, name):
    return float(second_half(ds, name).mean())


def summary(label, ds):
    ep = ds.potential_energy.values
    print(f"{label:18s} divu_rms {late_mean(ds, 'divu_rms'):.5f}  inner "
          f"{late_mean(ds, 'divu_rms_inner'):.5f}  surface {late_mean(ds, 'divu_rms_surface'):.5f}"
          f"  kernel density {late_mean(ds, 'kernel_density_mean'):.5f} (max |x-1| "
          f"{np.abs(second_half(ds, 'kernel_density_mean') - 1).max():.5f})  E_p/E_p(0) "
          f"{late_mean(ds, 'potential_energy') / ep[0]:.5f}  elevation "
          f"{late_mean(ds, 'elevation_centre'):.5f} m")


def check_sane(ds):
    assert int(ds.n_lost.values[-1]) == 0
    assert np.all(np.isfinite(ds.divu_rms.values))
    assert np.all(ds.mass.values == ds.mass.values[0])


# ------------------------------------------------------------------------------------
# 1. VEM / VEM+ with HPDC lower the velocity divergence (docs/theory.md §5, §6, §12)
# ------------------------------------------------------------------------------------
# Measured second-half (1-2 s) averages of the diagnostics (circular tank, dp = 0.01 m),
# and in brackets the same run with time.cfl = 0.2001 instead of 0.2, which shows how
# much a second-half average moves when the (chaotic) particle trajectories change:
#                       divu_rms            divu_rms_inner      divu_rms_surface
#   δR-SPH              0.02298 (0.02312)   0.01947 (0.01958)   0.02798 (0.02818)
#   δR-SPH-VEM-HPDC     0.02317 (0.02322)   0.01900 (0.01903)   0.02875 (0.02883)
#   δR-SPH-VEM+-HPDC    0.02436 (0.02407)   0.02012 (0.01996)   0.03023 (0.02977)
# Run-to-run spread: <= 0.6 % for the inner rms, <= 1.5 % for the total and surface rms.
# A "lower" that means something must exceed 1.5 % for the inner rms (2.5x its spread)
# and 3 % for the total and surface rms (2x their spread).


def divu_means(ds):
    return {k: late_mean(ds, k) for k in ("divu_rms", "divu_rms_inner", "divu_rms_surface")}


def test_vem_hpdc_lowers_interior_divergence(circular):
    # The part of the claim that holds: VEM-HPDC lowers the divergence of the inner
    # particles (category 3) by 2.4 % (2.8 % with cfl = 0.2001), 4x the run-to-run
    # spread of that average; required: more than 1.5 %.
    _, base, _ = circular("δR-SPH")
    _, vem, _ = circular("δR-SPH-VEM-HPDC")
    for label, ds in (("δR-SPH", base), ("δR-SPH-VEM-HPDC", vem)):
        check_sane(ds)
        summary(label, ds)
    a, b = divu_means(base), divu_means(vem)
    print(f"VEM-HPDC / δR-SPH: inner {b['divu_rms_inner'] / a['divu_rms_inner']:.4f}")
    assert b["divu_rms_inner"] < 0.985 * a["divu_rms_inner"]


@pytest.mark.xfail(strict=True, reason="the paper's divergence reduction is not reproduced by VEM/VEM+ as specified in docs/theory.md §5/§12, nor by any of the §12 design variants (benchmarks/vem_variants.py; docs/validation.md); an open finding")
def test_vem_hpdc_lowers_divu_rms(circular):
    # The paper's claim (docs/benchmarks.md §2): VEM-HPDC lowers divu_rms against δR-SPH.
    # Required: by more than 3 %. Measured: 1.008 x δR-SPH (1.004 with cfl = 0.2001), the
    # surface rms 1.028 x (1.023): no reduction. This test FAILS with parsph 0.1.0 (xfail, strict: a pass is reported); the
    # reasons are in the report (the rms is dominated by the surface and wall-vicinity
    # particles, where VEM's fluid-only divergence of §5.1 is not the divergence this
    # diagnostic measures, and a_VEM is capped at 5 % of |a|).
    _, base, _ = circular("δR-SPH")
    _, vem, _ = circular("δR-SPH-VEM-HPDC")
    a, b = divu_means(base), divu_means(vem)
    ratio = b["divu_rms"] / a["divu_rms"]
    print(f"VEM-HPDC / δR-SPH: divu_rms {ratio:.4f}, surface "
          f"{b['divu_rms_surface'] / a['divu_rms_surface']:.4f}")
    assert ratio < 0.97, f"VEM-HPDC divu_rms = {ratio:.3f} x δR-SPH: no reduction"


@pytest.mark.xfail(strict=True, reason="the paper's divergence reduction near the surface and the walls is not reproduced by VEM+ as one sweep (docs/theory.md §12.2), nor with eq. 4 solved to convergence over the Morris Laplacian or the nested operator (vem_plus_solver = 'cg', §12.3, §12.6: benchmarks/vem_variants.py, benchmarks/vem_projection.py; docs/validation.md); an open finding")
def test_vem_plus_hpdc_lowers_divergence_near_surface_and_walls(circular):
    # The paper's claim: VEM+-HPDC lowers divu_rms against δR-SPH, and removes the
    # divergence noise that VEM-HPDC leaves near the free surface and the walls
    # (categories 1, 2, 4): its surface rms must be lower than VEM-HPDC's by more than
    # 3 %, and its gain over VEM-HPDC must be larger at the surface than in the interior.
    # Measured: divu_rms 1.060 x δR-SPH (1.041 with cfl = 0.2001), surface 1.052 x
    # VEM-HPDC (1.033), inner 1.059 x VEM-HPDC (1.049): VEM+ raises the divergence
    # everywhere. This test FAILS with parsph 0.1.0 (xfail, strict; see the report: with the §12
    # option-B PPE the compressibility term dominates the diagonal, so p_VEM-II ~ 0.87
    # p_VEM in the interior (correlation 0.997) and "sum" nearly doubles VEM there, while
    # the Dirichlet condition makes p_VEM-II = 0 on categories 0, 1, 4, where VEM+ = VEM).
    _, base, _ = circular("δR-SPH")
    _, vem, _ = circular("δR-SPH-VEM-HPDC")
    _, vemp, _ = circular("δR-SPH-VEM+-HPDC")
    check_sane(vemp)
    summary("δR-SPH-VEM+-HPDC", vemp)
    a, b, c = divu_means(base), divu_means(vem), divu_means(vemp)
    total = c["divu_rms"] / a["divu_rms"]
    surf = c["divu_rms_surface"] / b["divu_rms_surface"]
    inner = c["divu_rms_inner"] / b["divu_rms_inner"]
    print(f"VEM+-HPDC / δR-SPH: divu_rms {total:.4f}; VEM+-HPDC / VEM-HPDC: surface "
          f"{surf:.4f}, inner {inner:.4f}")
    assert total < 0.97, f"VEM+-HPDC divu_rms = {total:.3f} x δR-SPH: no reduction"
    assert surf < 0.97, f"VEM+-HPDC surface divu_rms = {surf:.3f} x VEM-HPDC"
    assert surf < inner


# The acoustic part of the divergence. In the weakly forced circular tank above the rms is
# particle-scale noise of the divergence operator on a disordered lattice (its Shepard
# average over h is 6x smaller and does not change with VEM-HPDC either), which the
# kernel-smoothed corrections of VEM (c0^2 dt^2 <grad <div u>>) and HPDC cannot see.
# When a flow starts violently, the divergence is the compression/rarefaction of the
# acoustic waves (the paper's Fig. 3 description of δR-SPH); that is what these schemes
# remove. A dam break in a closed tank (runs/dambreak.toml at dp = 0.04 m, 1250 fluid
# particles) for 0.5 s, before the impact on the far wall, measured:
#                       mean divu_rms over 0-0.5 s
#   δR-SPH              0.0690
#   δR-SPH-HPDC         0.025 (not run here; HPDC does most of the work)
#   δR-SPH-VEM-HPDC     0.0245
#   δR-SPH-VEM+-HPDC    0.0238
# Required: both VEM variants with HPDC below half of δR-SPH's.

DAMBREAK_LABELS = {"δR-SPH": [], "δR-SPH-VEM-HPDC": VEM_HPDC, "δR-SPH-VEM+-HPDC": VEMP_HPDC}


def test_vem_hpdc_remove_acoustic_divergence(tmp_path, one_thread):
    means = {}
    for label, switches in DAMBREAK_LABELS.items():
        case = load_case(RUNS / "dambreak.toml", ["particles.dp=0.04", "time.t_end=0.5",
                                                   "output.fields_every=0.0",
                                                   "output.progress_every=1e9", *switches])
        assert scheme_label(case) == label
        out = tmp_path / label
        Run(case, out, echo=False).run()
        ds = open_run(out)
        check_sane(ds)
        means[label] = float(ds.divu_rms.values.mean())
        print(f"{label:18s} mean divu_rms over 0-0.5 s {means[label]:.4f}")
    base = means["δR-SPH"]
    assert means["δR-SPH-VEM-HPDC"] < 0.5 * base
    assert means["δR-SPH-VEM+-HPDC"] < 0.5 * base


# ------------------------------------------------------------------------------------
# 2. VCS keeps the kernel-sum density at rhoref (docs/theory.md §7)
# ------------------------------------------------------------------------------------

def test_vcs_removes_kernel_density_drift(circular):
    # Without VCS the mean kernel-sum density of the inner particles (category 3) drifts
    # away from 1 as the lattice disorders: measured over 1-2 s, mean 0.97696, i.e.
    # -2.3 % (|x - 1| between 0.022 and 0.024). With VCS the one Jacobi step per time step
    # holds it: mean 0.99984, max |x - 1| = 2.7e-4 over 1-2 s, once the start-up
    # transient (1e-2 at t ~ 0.6 s) has decayed; with the revision before 0f71495 (stale
    # wall concentrations) the excursion was 1.0e-3, the start of that decay. Band 2e-3
    # (7x the measured excursion); the drift must exceed 1e-2 = 5x the band (measured
    # 11x) for the comparison to mean anything.
    _, base, _ = circular("δR-SPH")
    _, vcs, _ = circular("δR-SPH-VCS")
    for label, ds in (("δR-SPH", base), ("δR-SPH-VCS", vcs)):
        check_sane(ds)
        summary(label, ds)
    kd_base = second_half(base, "kernel_density_mean")
    kd_vcs = second_half(vcs, "kernel_density_mean")
    # the two runs start from the same lattice: kernel density 1 at t = 0 in both
    assert base.kernel_density_mean.values[0] == pytest.approx(1.0, abs=1e-12)
    assert vcs.kernel_density_mean.values[0] == pytest.approx(1.0, abs=1e-12)
    assert np.abs(kd_vcs - 1.0).max() < 2e-3
    assert np.abs(kd_base - 1.0).min() > 1e-2
    # and the volume sum m/rho is the same to 0.1 % in both: VCS moves particles, it does
    # not change the (continuity) density (measured 0.99995 of V(0) for δR-SPH)
    for ds in (base, vcs):
        assert second_half(ds, "volume")[-1] / ds.volume.values[0] == pytest.approx(1, abs=1e-3)


# ------------------------------------------------------------------------------------
# 3. OPS alone expands the fluid; with VCS it does not (docs/theory.md §8.4, docs/benchmarks.md §2)
# ------------------------------------------------------------------------------------

def test_ops_expands_the_fluid_unless_vcs(circular):
    # Second-half averages (1-2 s), measured:
    #                      kernel density   E_p / E_p(0)   elevation at x = 0 [m]
    #   δR-SPH                0.97696          0.94256          0.14433
    #   δR-SPH-OPS            0.92568          0.97854          0.14872
    #   δR-SPH-VCS            0.99984          0.91604          0.14089
    #   δR-SPH-VCS-OPS        0.99952          0.91491          0.14032
    # (E_p falls from E_p(0) in every run: the lattice settles into the gaps along the
    # curved wall; the comparison is between runs at the same times. Run-to-run spread
    # of these averages for δR-SPH, cfl 0.2 vs 0.2001: < 1e-5, 4e-5 and 1e-5 m.)
    # OPS without VCS: kernel density -5.1 %, E_p +3.8 %, surface +4.4 mm (0.44 dp).
    # OPS with VCS:    kernel density -0.03 %, E_p -0.12 %, surface -0.57 mm.
    # Required without VCS: at least half the measured effect (-2.5 %, +2 %, +2 mm).
    # Required with VCS: |kernel density| < 0.25 %, |E_p| < 0.5 %, |surface| < 1 mm (8x,
    # 4x and 1.75x the measured values), each also below a quarter of the effect
    # without VCS in the same pair of runs (measured 0.006, 0.03, 0.13 of it).
    runs = {k: circular(k)[1] for k in ("δR-SPH", "δR-SPH-OPS", "δR-SPH-VCS",
                                         "δR-SPH-VCS-OPS")}
    for label, ds in runs.items():
        check_sane(ds)
        summary(label, ds)

    def effect(with_ops, without):
        a, b = runs[with_ops], runs[without]
        return (late_mean(a, "kernel_density_mean") - late_mean(b, "kernel_density_mean"),
                late_mean(a, "potential_energy") / late_mean(b, "potential_energy") - 1.0,
                late_mean(a, "elevation_centre") - late_mean(b, "elevation_centre"))

    kd1, ep1, el1 = effect("δR-SPH-OPS", "δR-SPH")
    kd2, ep2, el2 = effect("δR-SPH-VCS-OPS", "δR-SPH-VCS")
    print(f"OPS without VCS: kernel density {kd1:+.5f}, E_p {100 * ep1:+.2f} %, "
          f"elevation {1000 * el1:+.2f} mm")
    print(f"OPS with VCS:    kernel density {kd2:+.5f}, E_p {100 * ep2:+.2f} %, "
          f"elevation {1000 * el2:+.2f} mm")
    # without VCS: expansion
    assert kd1 < -0.025
    assert ep1 > 0.02
    assert el1 > 0.002
    # with VCS: none to speak of
    assert abs(kd2) < 2.5e-3 and abs(kd2) < 0.25 * abs(kd1)
    assert abs(ep2) < 5e-3 and abs(ep2) < 0.25 * abs(ep1)
    assert abs(el2) < 1e-3 and abs(el2) < 0.25 * abs(el1)


# ------------------------------------------------------------------------------------
# 4. OPS never moves a free-surface particle along its normal (docs/theory.md §8.4)
# ------------------------------------------------------------------------------------

def test_ops_free_surface_shift_is_tangential(monkeypatch, one_thread):
    # A coarse dam break (dp = 0.05 m, 800 fluid particles) for 400 steps: a flat top
    # (n = (0, 1)), a free right face (n = (1, 0)) and the rounding corner between them.
    # Every OPS call of the run is recorded with the categories and normals it was given
    # (those of the step's start, §8.4), and for every category-1 particle the shift
    # must be tangential: |dr . n| <= 1e-12 |dr| + 1e-20 m. The absolute part covers the
    # round-off of the projection S - (S.n) n, ~1e-16 |S| before projection (<= 2e-21 m
    # here, the shifts being < 2e-5 m): where S is nearly normal, the tangential remainder
    # is tiny and the relative bound alone cannot hold. Measured: max |dr.n|/|dr| 5e-8 (on
    # a particle with |dr| < 1e-12 m; 1e-9 among |dr| > 1e-12 m), every one of those
    # within 1e-20 m; max |dr.n| 1.4e-20 m, on a large shift, within 1e-12 |dr|.
    case = load_case(RUNS / "dambreak.toml", ["particles.dp=0.05", 'scheme.shifting="ops"'])
    s = build_solver(case)
    real = s.k.ops_shift
    rec = []

    def recording(P, ops_dt, *rest):
        real(P, ops_dt, *rest)
        kind, cat, normal = P.kind, P.cat, P.normal
        shift = rest[-1]
        fs = (kind == FLUID) & (cat == 1)
        inner = (kind == FLUID) & (cat == 3)
        rec.append((normal[fs].copy(), shift[fs].copy(), shift[inner].copy()))

    monkeypatch.setattr(s.k, "ops_shift", recording)
    for _ in range(400):
        s.step()
    assert len(rec) == 400
    n = np.concatenate([r[0] for r in rec])
    dr = np.concatenate([r[1] for r in rec])
    inner = np.concatenate([r[2] for r in rec])
    mag = np.hypot(dr[:, 0], dr[:, 1])
    along = np.abs((dr * n).sum(axis=1))
    worst = float((along / np.maximum(mag, 1e-300)).max())
    big = mag > 1e-12
    worst_big = float((along[big] / mag[big]).max())
    moved = mag > 0
    print(f"OPS on {len(n)} free-surface particle-steps: {moved.sum()} shifted, max "
          f"|dr| {mag.max():.2e} m, max |dr.n|/|dr| {worst:.1e} ({worst_big:.1e} where "
          f"|dr| > 1e-12 m), max |dr.n| {along.max():.1e} m; inner max |dr| "
          f"{np.hypot(*inner.T).max():.2e} m")
    assert np.all(along <= 1e-12 * mag + 1e-20)
    # teeth: the surface particles are shifted (tangentially), on both faces, and by
    # amounts comparable to the inner particles' shifts
    assert moved.sum() > 0.3 * len(n)
    assert np.any(moved & (np.abs(n[:, 0]) > 0.9)) and np.any(moved & (np.abs(n[:, 1]) > 0.9))
    assert mag.max() > 0.01 * np.hypot(*inner.T).max()
