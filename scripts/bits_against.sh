#!/bin/bash
# Do this checkout's results move a bit against another checkout's? Runs three short
# cases with both, on NP ranks each, and compares final.h5 and the time series with
# `parsph diff` (exit 0: identical, 1: a difference, listed):
#
#     NP=2 bash scripts/bits_against.sh REF [WORKDIR]
#
#   all-schemes   runs/demo.toml (SPHERIC Test 10, 2-D) with VEM+, HPDC, VCS and OPS on, 0.3 s
#   dambreak3d    runs/dambreak3d.toml, δR-SPH, 0.1 s
#   vem+-cg       runs/demo.toml with VEM+ solved to convergence (cg), 0.1 s
#
# REF is another parsph checkout (e.g. `git worktree add /tmp/ref main`); each run
# imports its own checkout's parsph (PYTHONPATH). Needs scripts/env.sh's MPI (sourced).
set -euo pipefail
ref=$(cd "$1" && pwd)
here=$(cd "$(dirname "$0")/.." && pwd)
work=${2:-$(mktemp -d)}
mkdir -p "$work"
np=${NP:-2}
source "$here/scripts/env.sh"

vem_plus="--set scheme.divergence='vem+'"
declare -A sets=(
  [all-schemes]="runs/demo.toml --set time.t_end=0.3 $vem_plus --set scheme.hpdc=true"
  [dambreak3d]="runs/dambreak3d.toml --set time.t_end=0.1"
  [vem+-cg]="runs/demo.toml --set time.t_end=0.1 $vem_plus --set scheme.vem_plus_solver='cg'"
)
sets[all-schemes]+=" --set scheme.vcs=true --set scheme.shifting='ops'"
status=0
for name in all-schemes dambreak3d vem+-cg; do
  for side in ref here; do
    tree=$([ $side = ref ] && echo "$ref" || echo "$here")
    out="$work/$name-$side"
    rm -rf "$out"
    # shellcheck disable=SC2086
    (cd "$tree" && PYTHONPATH="$tree" mpirun -n "$np" python -m parsph.cli run ${sets[$name]} \
        -o "$out" > "$out.log" 2>&1) || { echo "$name ($side) failed: $out.log"; exit 2; }
  done
  if python -m parsph.cli diff "$work/$name-ref/final.h5" "$work/$name-here/final.h5" \
      > "$work/$name.final.diff"; then
    echo "$name final.h5: identical"
  else
    echo "$name final.h5: differs ($work/$name.final.diff)"; status=1
  fi
  # the time series: every dataset byte for byte (the attributes hold the run's id)
  if python - "$work/$name-ref/timeseries.h5" "$work/$name-here/timeseries.h5" <<'PY'
import sys, h5py, numpy as np
a, b = (h5py.File(p, "r") for p in sys.argv[1:])
names = []
a.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
other = []
b.visititems(lambda n, o: other.append(n) if isinstance(o, h5py.Dataset) else None)
bad = sorted(set(names) ^ set(other)) + [n for n in names if n in b and not
       np.array_equal(a[n][()].view(np.uint8), b[n][()].view(np.uint8))]
print("  time series: " + (f"differs in {', '.join(bad)}" if bad else f"{len(names)} datasets"))
sys.exit(1 if bad else 0)
PY
  then echo "$name timeseries.h5: identical"; else echo "$name timeseries.h5: differs"; status=1; fi
done
exit $status
