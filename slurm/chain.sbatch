#!/bin/bash
# A parsph run longer than one job's time limit, as a chain of jobs that resubmits itself:
#   sbatch slurm/chain.sbatch            (from the checkout; see slurm/README.md)
# Each job starts the run (no checkpoint in OUT yet) or continues it (`parsph restart OUT`).
# Before the time limit Slurm sends SIGUSR1 to the run, which ends its step, checkpoints and
# exits 0. Then `parsph status OUT` decides: finished -> the chain ends; unfinished -> this
# script submits itself again (same variables); anything else -> the chain stops with a
# message. One line per job goes to OUT/chain.log.
#
# ======================= what you edit ==========================================
# Slurm resources of every job in the chain. The chain re-applies this job's time limit,
# task count, partition and job name to the next job, so `sbatch --time=... --ntasks=...`
# on the command line holds for the whole chain; for any other option (--signal, --output,
# --account, ...) use an #SBATCH line or its SBATCH_* variable (SBATCH_SIGNAL=USR1@600, ...),
# which every resubmission sees too.
#SBATCH --job-name=parsph-chain
#SBATCH --ntasks=2
#SBATCH --time=01:00:00
#SBATCH --output=slurm-%x-%j.out
# Warning signal to the run (the srun tasks; no "B:") this many seconds before the time
# limit. It must leave time to finish one step and write a checkpoint; Slurm may send it up
# to a minute earlier than asked.
#SBATCH --signal=USR1@300
#
# Run settings: each can also be given as an environment variable at submission,
#   CASE=runs/spheric10.toml OUT=out/s10 sbatch slurm/chain.sbatch
CASE=${CASE:-runs/demo.toml}          # case file, used by the first job only
OUT=${OUT:-out/chain}                 # output directory; the chain's identity
SETS=${SETS:-}                        # overrides for the first job's `parsph run`, space
                                      # separated, no spaces inside one:
                                      #   SETS='time.t_end=20 checkpoint.every_sim_time=1'
RESTART_SETS=${RESTART_SETS:-}        # overrides for every `parsph restart` (only time.*,
                                      # output.*, checkpoint.* may change), e.g. time.t_end=40
WALL_BUDGET=${WALL_BUDGET:-0}         # 0 = off; N = each job stops cleanly after N s of
                                      # stepping (time.wall_budget), for clusters that do not
                                      # deliver --signal; auto = this job's time limit minus
                                      # WALL_MARGIN
WALL_MARGIN=${WALL_MARGIN:-300}       # [s] for WALL_BUDGET=auto
MAX_RESUBMITS=${MAX_RESUBMITS:-20}    # guard: the chain ends after this many resubmissions
ENV_SCRIPT=${ENV_SCRIPT:-scripts/env.sh}   # sourced first (venv, MPI settings); on a cluster
                                      # put your `module load ...` there or in your own file
SRUN_ARGS=${SRUN_ARGS:-}              # extra srun options, e.g. '--mpi=pmix'
# ================================================================================
# Set by the chain itself (do not edit): how many times it has resubmitted itself, the step
# the previous job reached, and the script to submit again.
CHAIN_COUNT=${CHAIN_COUNT:-0}
CHAIN_LAST_STEP=${CHAIN_LAST_STEP:--1}
CHAIN_SCRIPT=${CHAIN_SCRIPT:-}

set -uo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
JOB=${SLURM_JOB_ID:-local}
T0=$SECONDS
mkdir -p "$OUT" || { echo "chain.sbatch: cannot create $OUT" >&2; exit 1; }
LOG="$OUT/chain.log"

# one line per job in OUT/chain.log (and in the job's Slurm output)
chainlog() {
  local line
  line="$(date '+%F %T') job $JOB resubmission $CHAIN_COUNT/$MAX_RESUBMITS: $*"
  echo "$line" >> "$LOG"
  echo "chain.sbatch: $line"
}
# stop the chain: log why and exit non-zero, so the job shows as FAILED
stop_chain() { chainlog "CHAIN STOPPED: $*"; exit 1; }

# scancel (and the time limit itself) send SIGTERM to the whole job: the run checkpoints and
# exits on it, and the chain must then not resubmit. (The warning SIGUSR1 goes to the srun
# tasks only, never here.) Trapping it also keeps this shell alive until srun has returned.
GOT_TERM=0
trap 'GOT_TERM=1' TERM

if [ -n "$ENV_SCRIPT" ]; then
  # shellcheck disable=SC1090
  source "$ENV_SCRIPT" || stop_chain "cannot source ENV_SCRIPT=$ENV_SCRIPT"
fi
export NUMBA_NUM_THREADS=1            # one numba thread per MPI rank

# The script to submit again: the file this job was submitted from (Slurm runs a copy).
if [ -z "$CHAIN_SCRIPT" ] && [ -n "${SLURM_JOB_ID:-}" ]; then
  CHAIN_SCRIPT=$(timeout 30 scontrol show job "$SLURM_JOB_ID" 2>/dev/null \
                 | sed -n 's/^ *Command=//p' | head -n 1)
fi
[ -n "$CHAIN_SCRIPT" ] && [ -r "$CHAIN_SCRIPT" ] || CHAIN_SCRIPT=$0

# this job's time limit ("1:00", "1-00:00:00", "UNLIMITED") and the seconds left of it
TIME_LIMIT=""
LEFT=""
if [ -n "${SLURM_JOB_ID:-}" ]; then
  read -r TIME_LIMIT LEFT_STR < <(timeout 30 squeue -h -j "$SLURM_JOB_ID" -o '%l %L' 2>/dev/null)
  if [[ "${LEFT_STR:-}" =~ ^(([0-9]+)-)?(([0-9]+):)?([0-9]+):([0-9]+)$ ]]; then
    LEFT=$(( 10#${BASH_REMATCH[2]:-0} * 86400 + 10#${BASH_REMATCH[4]:-0} * 3600
             + 10#${BASH_REMATCH[5]} * 60 + 10#${BASH_REMATCH[6]} ))
  fi
fi

status_of() {   # prints `parsph status` line; returns its exit code (parsph/status.py: 0
                # finished, 1 can be continued, 2 nothing to continue, 3 failed, 4 running,
                # 5 stopped at time.max_steps: the end a chain was given, as finished)
  python -m parsph.cli status "$OUT" 2>&1
}

# ---- start or continue the run
args=()
case "$WALL_BUDGET" in
  0|"") ;;
  auto)
    [ -n "$LEFT" ] || stop_chain "WALL_BUDGET=auto, but this job's time left is unknown"
    budget=$(( LEFT - WALL_MARGIN ))
    [ "$budget" -gt 0 ] || stop_chain "WALL_BUDGET=auto: time left ${LEFT} s <= WALL_MARGIN ${WALL_MARGIN} s"
    args+=(--set "time.wall_budget=$budget") ;;
  *) args+=(--set "time.wall_budget=$WALL_BUDGET") ;;
esac

if compgen -G "$OUT/checkpoints/ckpt_*.h5" >/dev/null; then
  line=$(status_of); st=$?
  case $st in
    0|5) # finished; RESTART_SETS may extend it (time.t_end=...), otherwise nothing to do
       [ -n "$RESTART_SETS" ] || { chainlog "$line; nothing to do"; exit 0; } ;;
    1) ;;
    *) stop_chain "$line" ;;
  esac
  for kv in $RESTART_SETS; do args+=(--set "$kv"); done
  cmd=(restart "$OUT" "${args[@]}")
elif [ "$CHAIN_COUNT" -gt 0 ]; then
  stop_chain "no checkpoint in $OUT/checkpoints, but this is resubmission $CHAIN_COUNT"
else
  for kv in $SETS; do args+=(--set "$kv"); done
  cmd=(run "$CASE" -o "$OUT" "${args[@]}")
fi

echo "chain.sbatch: job $JOB (resubmission $CHAIN_COUNT, ${SLURM_NTASKS:-?} tasks, time limit ${TIME_LIMIT:-?}): parsph ${cmd[*]}"
# -m mpi4py: an exception on one rank aborts every rank instead of hanging them
# shellcheck disable=SC2086
srun $SRUN_ARGS python -m mpi4py -m parsph.cli "${cmd[@]}"
rc=$?
ran="srun exit $rc after $(( SECONDS - T0 )) s"
[ "$GOT_TERM" = 0 ] || ran="$ran, got SIGTERM (scancel or time limit)"

# ---- decide
line=$(status_of); st=$?
# finished is finished, whatever srun says (the warning signal may come after the end)
[ "$st" -ne 0 ] && [ "$st" -ne 5 ] || { chainlog "$line; $ran; chain done"; exit 0; }
[ "$rc" -eq 0 ] || stop_chain "$ran; $line"
[ "$st" -eq 1 ] || stop_chain "$ran; $line"
[ "$GOT_TERM" = 0 ] || stop_chain "$line; $ran: not resubmitting; continue with: OUT=$OUT sbatch $CHAIN_SCRIPT"
step=$(sed -n 's/.* step \([0-9][0-9]*\),.*/\1/p' <<<"$line")
[ -n "$step" ] && [ "$step" -gt "$CHAIN_LAST_STEP" ] || stop_chain "$line; $ran; no progress since the previous job (step ${CHAIN_LAST_STEP})"
[ "$CHAIN_COUNT" -lt "$MAX_RESUBMITS" ] || stop_chain "$line; $ran; MAX_RESUBMITS=$MAX_RESUBMITS reached"

# ---- resubmit: the same script, settings and resources; the environment is passed on
# (--export=ALL) minus this job's SLURM_* variables
export CASE OUT SETS RESTART_SETS WALL_BUDGET WALL_MARGIN MAX_RESUBMITS ENV_SCRIPT SRUN_ARGS CHAIN_SCRIPT
sb=(--parsable --export=ALL)
[ -n "$TIME_LIMIT" ] && sb+=("--time=$TIME_LIMIT")
[ -n "${SLURM_NTASKS:-}" ] && sb+=("--ntasks=$SLURM_NTASKS")
[ -n "${SLURM_JOB_PARTITION:-}" ] && sb+=("--partition=$SLURM_JOB_PARTITION")
[ -n "${SLURM_JOB_NAME:-}" ] && sb+=("--job-name=$SLURM_JOB_NAME")
unset_slurm=()
for v in $(compgen -e | grep '^SLURM_' | grep -v '^SLURM_CONF$'); do unset_slurm+=(-u "$v"); done
if next=$(env "${unset_slurm[@]}" CHAIN_COUNT=$(( CHAIN_COUNT + 1 )) CHAIN_LAST_STEP="$step" \
           timeout 60 sbatch "${sb[@]}" "$CHAIN_SCRIPT" 2>&1); then
  chainlog "$line; $ran; resubmitted as job ${next%%;*}"
else
  stop_chain "$line; $ran; sbatch failed: $next"
fi
