#!/usr/bin/env bash
# The runs behind docs/validation.md (issue 6), each on NP MPI ranks with checkpoints, so an
# interrupted run continues where it stopped when this script is started again (a finished
# run is skipped). Results go to out/paper/<name>/.
#
#   bash runs/paper.sh [spheric|circular12|circular50|all]     (NP=2 by default)
#
# SPHERIC Test 10 (benchmarks.md §1): dp = 4 mm, 8.35 s, δR-SPH and all schemes on
# (δR-SPH-VEM+-HPDC-VCS-OPS). Circular tank (benchmarks.md §2) at dp = 5 mm (R/dp = 30,
# 2,166 particles; ~1 h per 50 s run on one core of this machine): 12 s with δR-SPH,
# δR-SPH-VEM-HPDC, δR-SPH-VEM+-HPDC for the divergence maps; 50 s with δR-SPH,
# δR-SPH-VCS, δR-SPH-OPS, δR-SPH-OPS-VCS for the drift.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
NP=${NP:-2}
OUT=${OUT:-out/paper}
ALL_ON=(--set 'scheme.divergence="vem+"' --set scheme.hpdc=true --set scheme.vcs=true
        --set 'scheme.shifting="ops"')
CKPT=(--set checkpoint.every_wall_time=600 --set checkpoint.every_sim_time=1.0)

launch() {   # launch NAME CASE [--set ...]: run, or continue, or skip if finished
  local name=$1 case=$2
  shift 2
  local out=$OUT/$name
  if parsph status "$out" >/dev/null 2>&1; then
    echo "== $name: finished ($(parsph status "$out"))"
    return 0
  fi
  local cmd=(scripts/mpirun-graceful -n "$NP" python -m mpi4py -m parsph.cli)
  if ls "$out"/checkpoints/ckpt_*.h5 >/dev/null 2>&1; then
    echo "== $name: continuing"
    NUMBA_NUM_THREADS=1 "${cmd[@]}" restart "$out"
  else
    echo "== $name: starting"
    NUMBA_NUM_THREADS=1 "${cmd[@]}" run "$case" -o "$out" "${CKPT[@]}" "$@"
  fi
}

spheric() {
  launch spheric10-dR runs/spheric10.toml --set time.t_end=8.35 --set output.timeseries_every=0.001
  launch spheric10-all runs/spheric10.toml --set time.t_end=8.35 --set output.timeseries_every=0.001 "${ALL_ON[@]}"
}

circular12() {
  local c=(runs/circular_tank.toml --set particles.dp=0.005 --set time.t_end=12
           --set output.fields_every=0.1)
  launch circ12-dR "${c[@]}"
  launch circ12-vem-hpdc "${c[@]}" --set 'scheme.divergence="vem"' --set scheme.hpdc=true
  launch circ12-vem+-hpdc "${c[@]}" --set 'scheme.divergence="vem+"' --set scheme.hpdc=true
}

circular50() {
  local c=(runs/circular_tank.toml --set particles.dp=0.005 --set time.t_end=50
           --set output.fields_every=0.5)
  launch circ50-dR "${c[@]}"
  launch circ50-vcs "${c[@]}" --set scheme.vcs=true
  launch circ50-ops "${c[@]}" --set 'scheme.shifting="ops"'
  launch circ50-ops-vcs "${c[@]}" --set 'scheme.shifting="ops"' --set scheme.vcs=true
}

case ${1:-all} in
  spheric) spheric ;;
  circular12) circular12 ;;
  circular50) circular50 ;;
  all) spheric; circular12; circular50 ;;
  *) echo "usage: bash runs/paper.sh [spheric|circular12|circular50|all]" >&2; exit 2 ;;
esac
