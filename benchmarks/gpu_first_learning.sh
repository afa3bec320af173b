#!/usr/bin/env bash
# The first learning result (issue 3) in one device call of at most 10 minutes: PPO on flat
# ground with the full guide held on, then the d10 evaluation with the guide off and on.
# (The throughput rows it once measured first are now gpu_speed.sh's "env" stage: their
# four compiles of 37-46 s each left training no time.) Run from the repo root on the GPU
# machine, after the preamble of ../shared/device/README.md, with OUT set (the device
# tool's output folder) and MJX_BIPED_COMMIT set to the commit being measured (the device
# copy has no .git):
#
#   MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) bash benchmarks/gpu_first_learning.sh
#   bash benchmarks/gpu_first_learning.sh ppo.action_std_scale=0.5   # words go to train.py
#
# Each stage has its own time limit and writes its log under a work folder, which is packed
# into $OUT/gpu_first_learning.tgz after every stage (the device tool returns at most 8
# files, and a call cut off at its limit still returns what was packed). Training gets what
# is left of TOTAL (s, the whole call) after the two evaluations, compile included (none
# under MIN_TRAIN s).
set -u
: "${OUT:?set OUT to the output folder}"
START=$(date +%s)
RESULT=$OUT
OUT=${WORK:-/tmp/gpu_first_learning}
mkdir -p "$OUT" && rm -f "$OUT/stages.txt"
TOTAL=${TOTAL:-570}
EVAL_LIMIT=${EVAL_LIMIT:-90}  # a GPU compile alone takes 37-46 s
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
echo "commit ${MJX_BIPED_COMMIT:-unknown}  date $(date -u +%F)" >> "$OUT/gpu.txt"
pack() {  # atomically: a half-written archive never replaces the last whole one
  echo "$1 rc=$2 at $(( $(date +%s) - START )) s" >> "$OUT/stages.txt"
  tar czf "$RESULT/.pack.tgz" -C "$(dirname "$OUT")" "$(basename "$OUT")" \
    && mv "$RESULT/.pack.tgz" "$RESULT/gpu_first_learning.tgz"
  cp "$OUT/stages.txt" "$RESULT/"
}

# 1. Flat ground, full guide held on the whole run, state-only policy (no depth camera).
TRAIN_BUDGET=${TRAIN_BUDGET:-$(( TOTAL - ($(date +%s) - START) - 2 * EVAL_LIMIT - 20 ))}
echo "train budget ${TRAIN_BUDGET} s" >> "$OUT/stages.txt"
if [ "$TRAIN_BUDGET" -lt "${MIN_TRAIN:-150}" ]; then  # compile alone takes about a minute
  echo "training skipped: under MIN_TRAIN=${MIN_TRAIN:-150} s left" >> "$OUT/stages.txt"
  pack "skip train" 0
  cat "$OUT/stages.txt"
  exit 0
fi
run="$OUT/flat-guide-held"
timeout $((TRAIN_BUDGET + 15)) python train.py --terrain flat --ablation guide-held \
  --num-envs 4096 --timesteps 300000000 --run-dir "$run" --no-progress \
  --time-budget "$TRAIN_BUDGET" env.depth.enabled=false num_evals=40 eval_trials=256 "$@" \
  > "$OUT/flat_train.log" 2>&1
rc=$?
# Only the latest checkpoint travels back (about 1 MB each; metrics and curve keep the rest).
ls -1d "$run"/checkpoints/[0-9]* 2>/dev/null | sort | head -n -1 | xargs -r rm -rf
pack "train" $rc

# 2. Its evaluation (the paper's d10 evaluation layout, 500 trials): guide off, then on.
for g in 0 1; do
  timeout "$EVAL_LIMIT" python eval.py "$run" --trials 500 --guide $g \
    --json "$OUT/flat_eval_guide$g.json" > "$OUT/flat_eval_guide$g.log" 2>&1
  pack "eval guide $g" $?
done
cat "$OUT/stages.txt"
tail -n 25 "$OUT/flat_train.log" "$OUT"/flat_eval_guide*.log
