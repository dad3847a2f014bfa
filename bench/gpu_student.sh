#!/usr/bin/env bash
# The low-level student GPU check, for a lent device (about 10 minutes in all), from a bare
# checkout (it makes the venv and the demo's motions when they are missing):
#   1. a short teacher run (4 minutes) on the bundled sample's motions;
#   2. DAgger distillation of that teacher into the keypoint student (3 minutes);
#   3. teacher and student end-effector errors side by side (humi eval lowlevel, mjlab on
#      the GPU), then the exported student in plain MuJoCo on the CPU (humi eval sim2sim).
#   bash bench/gpu_student.sh           # on the GPU
#   bash bench/gpu_student.sh --smoke   # the same steps, tiny, on the CPU (CI)
set -euo pipefail
source "$(dirname "$0")/gpu_setup.sh"
OUT=${OUT:-/tmp/humi-gpu-student}
rm -rf "$OUT/run" "$OUT/teacher" "$OUT/student" "$OUT/policy.onnx"  # this script's own outputs from a previous try
mkdir -p "$OUT"
if [ "$SCALE" = 1 ]; then ITERS=100000 TEACHER_S=240 STUDENT_S=180 SAVE_T=50 SAVE_S=25
else ITERS=2 TEACHER_S=600 STUDENT_S=600 SAVE_T=1 SAVE_S=1; fi
run_for "$TEACHER_S" "$OUT/teacher.log" "$HUMI" train lowlevel --motions "$MOTIONS" \
  --num-envs "$NUM_ENVS" --max-iterations "$ITERS" --device "$DEVICE" --save-interval "$SAVE_T" \
  --out "$OUT/teacher"
TEACHER=$(ls "$OUT"/teacher/model_*.pt | sort -t_ -k2 -n | tail -1)
echo "teacher: $TEACHER" | tee "$OUT/summary.txt"
run_for "$STUDENT_S" "$OUT/student.log" "$HUMI" train lowlevel-student --teacher "$TEACHER" \
  --motions "$MOTIONS" --num-envs "$NUM_ENVS" --max-iterations "$ITERS" --device "$DEVICE" \
  --save-interval "$SAVE_S" --out "$OUT/student"
STUDENT=$(ls "$OUT"/student/model_*.pt | sort -t_ -k2 -n | tail -1)
echo "student: $STUDENT" | tee -a "$OUT/summary.txt"
{ grep "Mean behavior loss" "$OUT/student.log" || true; } | awk 'NR==1 || NR%20==0' \
  | tee "$OUT/behavior_loss.txt"
for ckpt in "$TEACHER" "$STUDENT"; do
  "$HUMI" eval lowlevel --checkpoint "$ckpt" --motions "$MOTIONS" --device "$DEVICE" --json \
    | tee -a "$OUT/summary.txt"
done
"$HUMI" export lowlevel --checkpoint "$STUDENT" --out "$OUT/policy.onnx" | tee -a "$OUT/summary.txt"
"$HUMI" eval sim2sim --policy "$OUT/policy.onnx" --motions "$MOTIONS" --json \
  | tee -a "$OUT/summary.txt"
# The baseline: TWIST2's released tracker on the same motions through the same sim2sim
# (issue 33: does the manipulation-centric student beat a released tracker?).
TWIST2_ONNX=${TWIST2_ONNX:-../shared/peers/twist2/assets/ckpts/twist2_1017_20k.onnx}
if [ -f "$TWIST2_ONNX" ]; then
  "$HUMI" eval sim2sim --policy "$OUT/policy.onnx" --motions "$MOTIONS" --json \
    > "$OUT/student_sim2sim.json"
  "$HUMI" eval sim2sim --tracker twist2 --policy "$TWIST2_ONNX" --motions "$MOTIONS" --json \
    > "$OUT/twist2_sim2sim.json"
  "$PY" - "$OUT/student_sim2sim.json" "$OUT/twist2_sim2sim.json" <<'PYEOF' | tee -a "$OUT/summary.txt"
import json, sys
for name, path in zip(("humi student", "TWIST2 (released)"), sys.argv[1:]):
    r = json.load(open(path))
    falls = sum(m["fell_at_s"] is not None for m in r["per_motion"])
    print(f"{name:>18}: TCP error mean {r['ee_position_mean_mm']:.0f} mm, p95 "
          f"{r['ee_position_p95_mm']:.0f} mm, success {100 * r['success_rate']:.0f}%, "
          f"falls {falls}/{r['motions']}")
PYEOF
else
  echo "no TWIST2 release at $TWIST2_ONNX: the tracker baseline is skipped" | tee -a "$OUT/summary.txt"
fi
