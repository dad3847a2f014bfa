#!/usr/bin/env bash
# Every benchmark at a tiny size, so that none can rot: a moved name or a changed signature
# fails here (CI runs `make bench-smoke`), not when someone wants the figures. The figures it
# prints mean nothing at these sizes; `make bench` gives the real ones.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
run() {
  local start=$SECONDS
  echo "== $*"
  "$@"
  echo "-- $(( SECONDS - start )) s"
}
run "$PY" bench/ik.py --seconds 2
run "$PY" bench/sync.py --minutes 0.5
run "$PY" bench/preview_latency.py --seconds 2
run "$PY" bench/gripper.py --frames 12
run "$PY" bench/process.py
run "$PY" bench/highlevel_latency.py --repeats 1 --steps 1
run "$PY" bench/lowlevel_env.py --num-envs 4 --steps 5
run "$PY" bench/student_command.py --calls 50
run "$PY" bench/deploy_latency.py --seconds 12 --flood 20
run "$PY" bench/tracker.py --steps 20 --seconds 0.5
run bash bench/gpu_lowlevel.sh --smoke
run bash bench/gpu_student.sh --smoke
