#!/usr/bin/env bash
# The first learning result (issue 3) and the GPU throughput rows (issues 2, 5), in one
# device call of at most 10 minutes. Run from the repo root on the GPU machine, after the
# preamble of ../shared/device/README.md, with OUT set (the device tool's output folder) and
# MJX_BIPED_COMMIT set to the commit being measured (the device copy has no .git):
#
#   MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) bash benchmarks/gpu_first_learning.sh
#
# Each stage has its own time limit and writes its log under a work folder, so a slow stage
# costs only itself; at the end the folder is packed into $OUT/gpu_first_learning.tgz (the
# device tool returns at most 8 files). TRAIN_BUDGET (s, compile included) sets the training
# call's wall-clock.
set -u
: "${OUT:?set OUT to the output folder}"
RESULT=$OUT
OUT=${WORK:-/tmp/gpu_first_learning}
mkdir -p "$OUT"
TRAIN_BUDGET=${TRAIN_BUDGET:-270}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
echo "commit ${MJX_BIPED_COMMIT:-unknown}  date $(date -u +%F)" >> "$OUT/gpu.txt"

# 1. Flat ground, full guide held on the whole run, state-only policy (no depth camera).
run="$OUT/flat-guide-held"
timeout $((TRAIN_BUDGET + 60)) python train.py --terrain flat --ablation guide-held \
  --num-envs 4096 --timesteps 100000000 --run-dir "$run" --no-progress \
  --time-budget "$TRAIN_BUDGET" env.depth.enabled=false num_evals=50 eval_trials=256 \
  > "$OUT/flat_train.log" 2>&1
echo "train rc=$?" >> "$OUT/stages.txt"

# 2. Its evaluation (the paper's d10 evaluation layout, 500 trials): guide off, then on.
for g in 0 1; do
  timeout 75 python eval.py "$run" --trials 500 --guide $g --json "$OUT/flat_eval_guide$g.json" \
    > "$OUT/flat_eval_guide$g.log" 2>&1
  echo "eval guide $g rc=$?" >> "$OUT/stages.txt"
done

# 3. Environment throughput at the issue's batch sizes (JSON rewritten after each size).
timeout "${THROUGHPUT_LIMIT:-150}" python benchmarks/throughput.py --batch 8192 4096 1024 \
  --steps 120 --repeats 3 --json "$OUT/throughput_gpu.json" > "$OUT/throughput.log" 2>&1
echo "throughput rc=$?" >> "$OUT/stages.txt"
cat "$OUT/stages.txt"
tar czf "$RESULT/gpu_first_learning.tgz" -C "$(dirname "$OUT")" "$(basename "$OUT")"
cp "$OUT/stages.txt" "$OUT/throughput_gpu.json" "$RESULT/" 2>/dev/null
tail -n 25 "$OUT/flat_train.log" "$OUT"/flat_eval_guide*.log "$OUT/throughput.log"
