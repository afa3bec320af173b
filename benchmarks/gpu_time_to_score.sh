#!/usr/bin/env bash
# One device call: the time-to-score benchmark (issue 8) on TERRAIN, training into the
# experiments layout's run folder (results/runs/<terrain>/<ablation>[-blind]-s<seed>, named
# by time_to_score.py --results) so that
# `python -m mjx_biped.experiments main --terrain <terrain> --no-train` evaluates the same
# run for results/PAPER.md afterwards (issue 7), then packs results/ with only the latest
# checkpoint of each run into $OUT/results.tgz, and the JSON beside it.
#
#   TERRAIN=stairs BUDGET=470 MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) \
#     bash benchmarks/gpu_time_to_score.sh --keep-training --no-confirm ppo.num_envs=1024
#
# Trailing words go to benchmarks/time_to_score.py (flags and KEY=VALUE overrides).
set -u
: "${OUT:?set OUT to the output folder}"
TERRAIN=${TERRAIN:-stairs}
BUDGET=${BUDGET:-470}
TARGET=${TARGET:-57.6}
ABLATION=${ABLATION:-full}
EVAL_TABLES=${EVAL_TABLES:-main}
RESULTS=${RESULTS:-results}
mkdir -p "$RESULTS"
. "$(dirname "$0")/jax_cache.sh"
jax_cache_in  # JAX_CACHE_IN=.snap/jaxcache.tgz carries XLA's compile cache in
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$RESULTS/gpu.txt" 2>&1
timeout $((BUDGET + 100)) python benchmarks/time_to_score.py --terrain "$TERRAIN" \
  --target "$TARGET" --budget "$BUDGET" --ablation "$ABLATION" --results "$RESULTS" \
  --json "$OUT/time_to_score_$TERRAIN.json" "$@" > "$RESULTS/time_to_score-$TERRAIN.log" 2>&1
echo "time_to_score rc=$?" >> "$RESULTS/time_to_score-$TERRAIN.log"
# PAPER.md rows of the trained run (500 trials each) while the device time lasts.
if [ -n "$EVAL_TABLES" ]; then
  timeout "${EVAL_LIMIT:-120}" python -m mjx_biped.experiments $EVAL_TABLES --terrain "$TERRAIN" \
    --no-train --results "$RESULTS" > "$RESULTS/experiment-$TERRAIN.log" 2>&1
  echo "experiments rc=$?" >> "$RESULTS/experiment-$TERRAIN.log"
fi
bash "$(dirname "$0")/pack_results.sh" "$RESULTS" "$OUT/results.tgz"
jax_cache_out
tail -n 12 "$RESULTS/time_to_score-$TERRAIN.log" "$RESULTS/experiment-$TERRAIN.log" 2>/dev/null
