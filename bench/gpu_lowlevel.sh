#!/usr/bin/env bash
# The low-level GPU check, for a lent device (about 10 minutes in all):
#   1. env-steps/s of Humi-Tracking-G1 and mjlab's stock tracking task at 4096 environments;
#   2. a short teacher training (at most 8 minutes) on the bundled sample's motions;
#   3. its reward and end-effector error curves from TensorBoard.
# Needs `make demo DEMO_ARGS=--no-serve` to have written demo_out/dataset/motions.
set -euo pipefail
PY=${PY:-.venv/bin/python}
OUT=${OUT:-/tmp/humi-gpu}
mkdir -p "$OUT"
$PY bench/lowlevel_env.py --num-envs 4096 --steps 200 --device cuda:0 2>&1 | grep -A4 "^4096 env" | tee "$OUT/env_steps.txt"
timeout 480 .venv/bin/humi train lowlevel --motions demo_out/dataset/motions --num-envs 4096 \
  --max-iterations 400 --device cuda:0 --save-interval 100 --out "$OUT/run" > "$OUT/train.log" 2>&1 || true
$PY bench/lowlevel_curves.py "$OUT/run" --every 20 | tee "$OUT/curves.txt"
