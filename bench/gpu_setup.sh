# Sourced by the GPU scripts: from a bare checkout, make what they need (the venv, the demo
# dataset's motions), and read the size flag. `--smoke` runs the same steps at a tiny size
# on the CPU (CI runs it, so the scripts cannot rot); without it the sizes are the GPU's.
cd "$(dirname "${BASH_SOURCE[0]}")/.."
SMOKE=0
for arg in "$@"; do
  case "$arg" in
    --smoke) SMOKE=1 ;;
    *) echo "usage: $0 [--smoke]" >&2; exit 2 ;;
  esac
done
make -s .venv/.humi-installed
PY=${PY:-.venv/bin/python}
HUMI=${HUMI:-.venv/bin/humi}
MOTIONS=${MOTIONS:-demo_out/dataset/motions}
if ! ls "$MOTIONS"/episode_*.npz >/dev/null 2>&1; then
  echo "no motions in $MOTIONS: running make demo DEMO_ARGS=--no-serve first" >&2
  make -s demo DEMO_ARGS=--no-serve
fi
if [ "$SMOKE" = 1 ]; then
  DEVICE=cpu NUM_ENVS=4 SCALE=0
else
  DEVICE=cuda:0 NUM_ENVS=4096 SCALE=1
fi

# run_for SECONDS LOG CMD...: CMD under a time limit (a limit reached is the plan, not a
# failure); any other failure prints the log's tail and stops the script.
run_for() {
  local seconds=$1 log=$2 rc=0
  shift 2
  timeout "$seconds" "$@" > "$log" 2>&1 || rc=$?
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 124 ]; then
    echo "failed ($rc): $*" >&2
    tail -n 20 "$log" >&2
    exit 1
  fi
}
