#!/usr/bin/env bash
# The runs behind docs/validation.md, each on NP MPI ranks with checkpoints, so an
# interrupted run continues where it stopped when this script is started again (a finished
# run is skipped). Results go to out/paper/<name>/.
#
#   bash runs/paper.sh [spheric|soundspeed|circular12|vemcg|circular50|three_d|fidelity|all|RUN ...]
#                                                                          (NP=2 default)
#
# RUN is one run's name (spheric10-dR, spheric10-all, spheric10-dR-c30, spheric10-dR-c40,
# circ12-dR, circ12-vem-hpdc, circ12-vem+-hpdc, the converged VEM+ runs circ12-vem+cg-hpdc,
# circ12-vem+cg-hpdc-nocap, circ12-vem+cg2-hpdc (p_VEM-II alone), circ12-vem+cg2-hpdc-nocap,
# spheric10-all-cg (all schemes with the converged VEM+, to the first impact, 2.75 s),
# circ50-dR, circ50-vcs, circ50-ops,
# circ50-ops-vcs, the 3-D runs dambreak3d (SPHERIC Test 2, 6 s) and spheric10_3d (SPHERIC
# Test 10 in 3-D to the first impact, 2.5 s) with spheric10-dR-dp8-2d (its 2-D section at
# the same dp, 2 min), each under an hour on 2 ranks here, and
# spheric10-all-dp2, the resolution study, which `all` leaves out; the fidelity runs of
# group fidelity (also left out of `all`): the dissipation sweep to the first
# impact and its ringing, 2.75 s: δR-SPH as it is (spheric10-dR-first), with artificial
# viscosity 0.005, 0.01, 0.02 (spheric10-dR-a005, -a01, -a02), with the Riemann limiter
# beta0 = 0 and 5 (spheric10-dR-b0, -b5; default 15) and with water's viscosity and
# no-slip walls (spheric10-dR-nu-first); the 8.35 s runs with water's viscosity
# (spheric10-dR-nu) and at dp = 2 mm (spheric10-dR-dp2); SPHERIC Test 10 in 3-D at dp =
# 6 mm to 8.35 s (spheric10_3d-dp6, about 4 h on 2 ranks, and its 2-D section
# spheric10-dR-dp6-2d, 20 min on 1; spheric10_3d-dp6-nu with water's viscosity and
# no-slip walls, so that the side walls drag); the 50 s circular tank at dp =
# 2.5 mm (circ50-dR-dp25, circ50-vcs-dp25)), so two streams can share the machine, e.g. `NP=1 bash runs/paper.sh circ50-dR circ50-vcs &`
# and `NP=1 bash runs/paper.sh circ50-ops circ50-ops-vcs &`.
#
# SPHERIC Test 10 (docs/benchmarks.md §1): dp = 4 mm, 8.35 s, δR-SPH and all schemes on
# (δR-SPH-VEM+-HPDC-VCS-OPS); spheric10-all-dp2 repeats the latter at dp = 2 mm (about 8
# times the cost: 4 times the particles, half the time step). spheric10-dR-c30 and -c40
# repeat δR-SPH to the first impact and its ringing (2.75 s) with 1.5 and 2 times the speed
# of sound (physics.coef_sound 30, 40 instead of 20). Circular tank (docs/benchmarks.md §2) at
# dp = 5 mm (R/dp = 30, 2,166 particles; ~1 h per 50 s run on one core of this machine):
# 12 s with δR-SPH, δR-SPH-VEM-HPDC, δR-SPH-VEM+-HPDC for the divergence maps; 50 s with
# δR-SPH, δR-SPH-VCS, δR-SPH-OPS, δR-SPH-OPS-VCS for the drift.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
NP=${NP:-2}
OUT=${OUT:-out/paper}
ALL_ON=(--set 'scheme.divergence="vem+"' --set scheme.hpdc=true --set scheme.vcs=true
        --set 'scheme.shifting="ops"')
CKPT=(--set checkpoint.every_wall_time=600 --set checkpoint.every_sim_time=1.0)
# VEM+ as the paper writes it: eq. 4 solved to convergence each step
VEMCG=(--set 'scheme.divergence="vem+"' --set scheme.hpdc=true --set 'scheme.vem_plus_solver="cg"')

launch() {   # launch NAME CASE [--set ...]: run, or continue, or skip if finished
  local name=$1 case=$2
  shift 2
  local out=$OUT/$name
  if parsph status "$out" >/dev/null 2>&1; then
    echo "== $name: finished ($(parsph status "$out"))"
    return 0
  fi
  # --bind-to none: Open MPI pins rank 0 of every job to core 0, so two concurrent streams
  # would share one core (measured: 109 instead of 215 steps/s each)
  local cmd=(scripts/mpirun-graceful --bind-to none -n "$NP" python -m mpi4py -m parsph.cli)
  if ls "$out"/checkpoints/ckpt_*.h5 >/dev/null 2>&1; then
    echo "== $name: continuing"
    NUMBA_NUM_THREADS=1 "${cmd[@]}" restart "$out"
  else
    echo "== $name: starting"
    # --overwrite: a start that never reached its first checkpoint cannot be continued
    NUMBA_NUM_THREADS=1 "${cmd[@]}" run "$case" -o "$out" --overwrite "${CKPT[@]}" "$@"
  fi
}

# water's viscosity, laminar term, and no-slip walls (docs/theory.md §4.4, §9.5)
WATER=(--set physics.nu=1e-6 --set physics.no_slip=true)
SPHERIC=(runs/spheric10.toml --set time.t_end=8.35 --set output.timeseries_every=0.001)
CIRC12=(runs/circular_tank.toml --set particles.dp=0.005 --set time.t_end=12
        --set output.fields_every=0.1)
CIRC50=(runs/circular_tank.toml --set particles.dp=0.005 --set time.t_end=50
        --set output.fields_every=0.5)

run_one() {   # run_one NAME: the case and switches of one named run
  case $1 in
    spheric10-dR)    launch "$1" "${SPHERIC[@]}" ;;
    spheric10-all)   launch "$1" "${SPHERIC[@]}" "${ALL_ON[@]}" ;;
    spheric10-dR-c30) launch "$1" "${SPHERIC[@]}" --set time.t_end=2.75 --set physics.coef_sound=30 ;;
    spheric10-dR-c40) launch "$1" "${SPHERIC[@]}" --set time.t_end=2.75 --set physics.coef_sound=40 ;;
    spheric10-all-dp2) launch "$1" "${SPHERIC[@]}" "${ALL_ON[@]}" --set particles.dp=0.002 ;;
    spheric10-all-cg) launch "$1" "${SPHERIC[@]}" "${ALL_ON[@]}" --set 'scheme.vem_plus_solver="cg"' --set time.t_end=2.75 ;;
    circ12-dR)       launch "$1" "${CIRC12[@]}" ;;
    circ12-vem-hpdc) launch "$1" "${CIRC12[@]}" --set 'scheme.divergence="vem"' --set scheme.hpdc=true ;;
    circ12-vem+-hpdc) launch "$1" "${CIRC12[@]}" --set 'scheme.divergence="vem+"' --set scheme.hpdc=true ;;
    circ12-vem+cg-hpdc) launch "$1" "${CIRC12[@]}" "${VEMCG[@]}" ;;
    circ12-vem+cg-hpdc-nocap) launch "$1" "${CIRC12[@]}" "${VEMCG[@]}" --set scheme.vem_threshold=0 ;;
    circ12-vem+cg2-hpdc) launch "$1" "${CIRC12[@]}" "${VEMCG[@]}" --set 'scheme.vem_plus_pressure="secondary"' ;;
    circ12-vem+cg2-hpdc-nocap) launch "$1" "${CIRC12[@]}" "${VEMCG[@]}" --set 'scheme.vem_plus_pressure="secondary"' --set scheme.vem_threshold=0 ;;
    circ50-dR)       launch "$1" "${CIRC50[@]}" ;;
    circ50-vcs)      launch "$1" "${CIRC50[@]}" --set scheme.vcs=true ;;
    circ50-ops)      launch "$1" "${CIRC50[@]}" --set 'scheme.shifting="ops"' ;;
    circ50-ops-vcs)  launch "$1" "${CIRC50[@]}" --set 'scheme.shifting="ops"' --set scheme.vcs=true ;;
    spheric10-dR-dp2) launch "$1" "${SPHERIC[@]}" --set particles.dp=0.002 ;;
    spheric10-dR-nu) launch "$1" "${SPHERIC[@]}" "${WATER[@]}" ;;
    spheric10-dR-first) launch "$1" "${SPHERIC[@]}" --set time.t_end=2.75 ;;
    spheric10-dR-nu-first) launch "$1" "${SPHERIC[@]}" "${WATER[@]}" --set time.t_end=2.75 ;;
    spheric10-dR-a005) launch "$1" "${SPHERIC[@]}" --set time.t_end=2.75 --set physics.alpha=0.005 ;;
    spheric10-dR-a01) launch "$1" "${SPHERIC[@]}" --set time.t_end=2.75 --set physics.alpha=0.01 ;;
    spheric10-dR-a02) launch "$1" "${SPHERIC[@]}" --set time.t_end=2.75 --set physics.alpha=0.02 ;;
    spheric10-dR-b0) launch "$1" "${SPHERIC[@]}" --set time.t_end=2.75 --set scheme.beta0=0 ;;
    spheric10-dR-b5) launch "$1" "${SPHERIC[@]}" --set time.t_end=2.75 --set scheme.beta0=5 ;;
    circ50-dR-dp25)  launch "$1" "${CIRC50[@]}" --set particles.dp=0.0025 ;;
    circ50-vcs-dp25) launch "$1" "${CIRC50[@]}" --set particles.dp=0.0025 --set scheme.vcs=true ;;
    dambreak3d)      launch "$1" runs/dambreak3d.toml ;;
    spheric10_3d)    launch "$1" runs/spheric10_3d.toml ;;
    # the 3-D resolution study: dp = 6 mm (122,136 particles), all four impacts
    spheric10_3d-dp6) launch "$1" runs/spheric10_3d.toml --set particles.dp=0.006 \
                      --set time.t_end=8.35 --set output.fields_every=0.1 ;;
    spheric10_3d-dp6-nu) launch "$1" runs/spheric10_3d.toml --set particles.dp=0.006 \
                      --set time.t_end=8.35 --set output.fields_every=0.1 "${WATER[@]}" ;;
    # the 2-D section of spheric10_3d: the same dp, h, lattice and fill, in 2-D
    spheric10-dR-dp8-2d) launch "$1" runs/spheric10.toml --set particles.dp=0.008 \
                         --set particles.hdp=1.5 --set time.t_end=2.5 --set output.timeseries_every=0.001 ;;
    # the 2-D section of spheric10_3d-dp6 (dp = 6 mm, h = 1.5 dp), all four impacts
    spheric10-dR-dp6-2d) launch "$1" "${SPHERIC[@]}" --set particles.dp=0.006 --set particles.hdp=1.5 ;;
    *) echo "paper.sh: unknown run '$1' (see the usage line)" >&2; exit 2 ;;
  esac
}

GROUP_spheric=(spheric10-dR spheric10-all)
GROUP_soundspeed=(spheric10-dR-c30 spheric10-dR-c40)
GROUP_circular12=(circ12-dR circ12-vem-hpdc circ12-vem+-hpdc)
GROUP_vemcg=(circ12-vem+cg-hpdc circ12-vem+cg-hpdc-nocap circ12-vem+cg2-hpdc
             circ12-vem+cg2-hpdc-nocap spheric10-all-cg)
GROUP_circular50=(circ50-dR circ50-vcs circ50-ops circ50-ops-vcs)
GROUP_three_d=(dambreak3d spheric10_3d spheric10-dR-dp8-2d)
GROUP_fidelity=(spheric10-dR-first spheric10-dR-a005 spheric10-dR-a01 spheric10-dR-a02
                spheric10-dR-b0 spheric10-dR-b5 spheric10-dR-nu-first spheric10-dR-nu
                spheric10-dR-dp2 spheric10_3d-dp6 spheric10-dR-dp6-2d spheric10_3d-dp6-nu
                circ50-dR-dp25 circ50-vcs-dp25)

[ $# -gt 0 ] || set -- all
for arg in "$@"; do
  case $arg in
    spheric) names=("${GROUP_spheric[@]}") ;;
    soundspeed) names=("${GROUP_soundspeed[@]}") ;;
    circular12) names=("${GROUP_circular12[@]}") ;;
    vemcg) names=("${GROUP_vemcg[@]}") ;;
    circular50) names=("${GROUP_circular50[@]}") ;;
    three_d) names=("${GROUP_three_d[@]}") ;;
    fidelity) names=("${GROUP_fidelity[@]}") ;;
    all) names=("${GROUP_spheric[@]}" "${GROUP_soundspeed[@]}" "${GROUP_circular12[@]}"
                "${GROUP_vemcg[@]}" "${GROUP_circular50[@]}" "${GROUP_three_d[@]}") ;;
    -h|--help) sed -n '2,/^[^#]/p' "$0" | grep '^#'; exit 0 ;;
    *) names=("$arg") ;;
  esac
  for name in "${names[@]}"; do run_one "$name"; done
done
