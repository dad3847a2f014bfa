#!/usr/bin/env bash
# The low-level GPU check, for a lent device (about 10 minutes in all), from a bare checkout
# (it makes the venv and the demo's motions when they are missing):
#   1. env-steps/s of Humi-Tracking-G1 and mjlab's stock tracking task at 4096 environments;
#   2. a short teacher training (at most 8 minutes) on the bundled sample's motions;
#   3. its reward and end-effector error curves from TensorBoard.
#   bash bench/gpu_lowlevel.sh           # on the GPU
#   bash bench/gpu_lowlevel.sh --smoke   # the same steps, tiny, on the CPU (CI)
set -euo pipefail
source "$(dirname "$0")/gpu_setup.sh"
OUT=${OUT:-/tmp/humi-gpu}
rm -rf "$OUT/run" "$OUT/teacher" "$OUT/student"  # this script's own runs from a previous try
mkdir -p "$OUT"
if [ "$SCALE" = 1 ]; then STEPS=200 ITERS=400 SAVE=100 LIMIT=480 EVERY=20
else STEPS=5 ITERS=2 SAVE=1 LIMIT=600 EVERY=1; fi
$PY bench/lowlevel_env.py --num-envs "$NUM_ENVS" --steps "$STEPS" --device "$DEVICE" \
  | tee "$OUT/env_steps.txt"
run_for "$LIMIT" "$OUT/train.log" "$HUMI" train lowlevel --motions "$MOTIONS" \
  --num-envs "$NUM_ENVS" --max-iterations "$ITERS" --device "$DEVICE" --save-interval "$SAVE" \
  --out "$OUT/run"
$PY bench/lowlevel_curves.py "$OUT/run" --every "$EVERY" | tee "$OUT/curves.txt"
