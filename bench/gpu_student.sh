#!/usr/bin/env bash
# The low-level student GPU check, for a lent device (about 10 minutes in all):
#   1. a short teacher run (4 minutes) on the bundled sample's motions;
#   2. DAgger distillation of that teacher into the keypoint student (3 minutes);
#   3. teacher and student end-effector errors side by side (humi eval lowlevel, mjlab on
#      the GPU), then the exported student in plain MuJoCo on the CPU (humi eval sim2sim).
# Needs `make demo DEMO_ARGS=--no-serve` to have written demo_out/dataset/motions.
set -uo pipefail
HUMI=${HUMI:-.venv/bin/humi}
OUT=${OUT:-/tmp/humi-gpu-student}
MOTIONS=${MOTIONS:-demo_out/dataset/motions}
mkdir -p "$OUT"
timeout 240 "$HUMI" train lowlevel --motions "$MOTIONS" --num-envs 4096 --max-iterations 100000 \
  --device cuda:0 --save-interval 50 --out "$OUT/teacher" > "$OUT/teacher.log" 2>&1
TEACHER=$(ls "$OUT"/teacher/model_*.pt | sort -t_ -k2 -n | tail -1)
echo "teacher: $TEACHER" | tee "$OUT/summary.txt"
timeout 180 "$HUMI" train lowlevel-student --teacher "$TEACHER" --motions "$MOTIONS" \
  --num-envs 4096 --max-iterations 100000 --device cuda:0 --save-interval 25 \
  --out "$OUT/student" > "$OUT/student.log" 2>&1
STUDENT=$(ls "$OUT"/student/model_*.pt | sort -t_ -k2 -n | tail -1)
echo "student: $STUDENT" | tee -a "$OUT/summary.txt"
grep "Mean behavior loss" "$OUT/student.log" | awk 'NR==1 || NR%20==0' | tee "$OUT/behavior_loss.txt"
for ckpt in "$TEACHER" "$STUDENT"; do
  "$HUMI" eval lowlevel --checkpoint "$ckpt" --motions "$MOTIONS" --device cuda:0 --json \
    2>/dev/null | tee -a "$OUT/summary.txt"
done
"$HUMI" export lowlevel --checkpoint "$STUDENT" --out "$OUT/policy.onnx" | tee -a "$OUT/summary.txt"
"$HUMI" eval sim2sim --policy "$OUT/policy.onnx" --motions "$MOTIONS" --json 2>/dev/null \
  | tee -a "$OUT/summary.txt"
