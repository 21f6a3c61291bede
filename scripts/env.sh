# Source before running parsph by hand: `source scripts/env.sh`.
export VENV=${VENV:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/.venv}
export PATH="$VENV/bin:$PATH"
if [ "$(id -u)" = 0 ]; then            # Open MPI refuses root without both of these
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
export OMPI_MCA_rmaps_base_oversubscribe=1   # allow more ranks than cores
