#!/bin/bash
# One parsph run as one Slurm job:  sbatch slurm/run.sbatch   (from the checkout).
# See slurm/README.md. For runs longer than one job's time limit use slurm/chain.sbatch.
#
# ======================= what you edit ==========================================
# Slurm resources. Options on the sbatch command line override these lines.
#SBATCH --job-name=parsph
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=2
#SBATCH --time=01:00:00
#SBATCH --output=slurm-%x-%j.out
# SIGUSR1 to the run (the srun tasks) this many seconds before the time limit: it ends its
# step, writes a checkpoint and exits 0, so `parsph restart OUT` can continue it later.
#SBATCH --signal=USR1@300
#
# Run settings: each can also be given as an environment variable at submission,
#   CASE=runs/spheric10.toml OUT=out/s10 sbatch slurm/run.sbatch
CASE=${CASE:-runs/demo.toml}          # case file (relative to the submit directory)
OUT=${OUT:-out/${SLURM_JOB_NAME:-parsph}-${SLURM_JOB_ID:-local}}   # output directory
SETS=${SETS:-}                        # extra overrides, space separated, no spaces inside one:
                                      #   SETS='time.t_end=5 checkpoint.every_sim_time=0.5'
T_END=${T_END:-}                      # simulated end time [s] (--t-end); empty = the case's
ACTION=${ACTION:-run}                 # run = start CASE into OUT; restart = continue OUT
OVERWRITE=${OVERWRITE:-0}             # 1 = ACTION=run replaces a run that OUT holds
                                      # (parsph run --overwrite); 0 = such an OUT is refused
ENV_SCRIPT=${ENV_SCRIPT:-scripts/env.sh}   # sourced first (venv, MPI settings); on a cluster
                                      # put your `module load ...` there or in your own file
SRUN_ARGS=${SRUN_ARGS:-}              # extra srun options, e.g. '--mpi=pmix'
# The run's layout: nodes and MPI ranks per node (default: the whole allocation). Ask for
# the allocation to match: NODES=16 TASKS_PER_NODE=64 sbatch --nodes=16 --ntasks-per-node=64
NODES=${NODES:-${SLURM_JOB_NUM_NODES:-1}}
TASKS_PER_NODE=${TASKS_PER_NODE:-${SLURM_NTASKS_PER_NODE:-}}
# ================================================================================
set -uo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
if [ -n "$ENV_SCRIPT" ]; then
  # shellcheck disable=SC1090
  source "$ENV_SCRIPT" || { echo "run.sbatch: cannot source $ENV_SCRIPT" >&2; exit 1; }
fi
export NUMBA_NUM_THREADS=1            # one numba thread per MPI rank

args=()
for kv in $SETS; do args+=(--set "$kv"); done
[ -n "$T_END" ] && args+=(--t-end "$T_END")
case "$ACTION" in
  run)     cmd=(run "$CASE" -o "$OUT" "${args[@]}")
           [ "$OVERWRITE" = 1 ] && cmd+=(--overwrite) ;;
  restart) cmd=(restart "$OUT" "${args[@]}") ;;
  *) echo "run.sbatch: ACTION must be run or restart, not '$ACTION'" >&2; exit 1 ;;
esac

layout=(--nodes="$NODES")
if [ -n "$TASKS_PER_NODE" ]; then
  if [ -n "${SLURM_NTASKS:-}" ] && [ $((NODES * TASKS_PER_NODE)) -gt "$SLURM_NTASKS" ]; then
    echo "run.sbatch: NODES x TASKS_PER_NODE = $((NODES * TASKS_PER_NODE)) ranks, but the" \
         "allocation has $SLURM_NTASKS tasks: submit with --nodes=$NODES" \
         "--ntasks-per-node=$TASKS_PER_NODE" >&2
    exit 1
  fi
  layout+=(--ntasks-per-node="$TASKS_PER_NODE" --ntasks=$((NODES * TASKS_PER_NODE)))
fi
echo "run.sbatch: job ${SLURM_JOB_ID:-?}, ${NODES} node(s) x ${TASKS_PER_NODE:-all} task(s)" \
     "per node: parsph ${cmd[*]}"
# -m mpi4py: an exception on one rank aborts every rank instead of hanging them
# shellcheck disable=SC2086
srun "${layout[@]}" $SRUN_ARGS python -m mpi4py -m parsph.cli "${cmd[@]}"
rc=$?
status=$(python -m parsph.cli status "$OUT" 2>&1)
echo "run.sbatch: srun exit $rc; $status"
exit "$rc"
