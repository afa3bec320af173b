#!/usr/bin/env bash
# One experiments cell per terrain, side by side on one GPU in one device call: terrain T
# trains (or resumes) into results-T/ with the same overrides, each process given an equal
# share of FRACTION (default 0.8) of the GPU's memory, and each folder is packed into
# $OUT/results-T.tgz (only the latest checkpoint of a run, so the next call can resume it
# when every results-T/ is carried back). With PRESETS (a list of preset names), there is
# one cell per terrain and preset instead: `--presets P` of TABLES into results-T-P/,
# packed into $OUT/results-T-P.tgz (a table's ablation rows as one call). Cells side by side
# split the card rather than add to it, and every cell compiles for itself, at once: two
# blind 256-env cells trained at 24-26k steps/s each on an H200 (dde09ac), and one alone
# at 47-55k (e1b24e9, RESULTS.md 2026-12-24, both days' calls on H200s); two with the depth
# camera got 19-20k each against 39-44k alone (2026-12-21). (The 51k of a blind cell
# "shared" on 2026-12-21 was beside a depth cell that was mostly compiling.) So side by
# side trains as many steps in all, each cell half of them; it saves the compiles' and the
# calls' start-up time, and one alone gets each cell furthest per call. Eight blind cells together took under 35k steps/s, compiles
# included (2026-12-24): none finished its first epoch of 2.29M steps (num_evals=10) in 520
# s, and a time budget is checked only between epochs, so nothing came back. Keep a cell's
# epoch (num_timesteps / (num_evals - 1)) small enough that the first ends well inside
# BUDGET at the shared rate.
# The steps/s each logs are shared-GPU figures, not throughput benchmarks.
#
#   TERRAINS="gaps hurdles stairs steps" BUDGET=420 TABLES=main TRIALS=128 \
#     MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) \
#     bash benchmarks/gpu_experiment_terrains.sh ppo.num_envs=256 num_evals=40
#   TERRAINS=flat PRESETS="no-curriculum no-link" TABLES="ablations perturbations" \
#     BUDGET=380 TRIALS=64 MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) \
#     bash benchmarks/gpu_experiment_terrains.sh ppo.num_envs=256 env.depth.enabled=false
#
# Trailing KEY=VALUE words are TrainConfig overrides for new runs, the same for every cell.
set -u
: "${OUT:?set OUT to the output folder}"
: "${TERRAINS:?set TERRAINS to the terrains to train, e.g. \"gaps stairs\"}"
# 0.9 for four cells left too little for the fourth CUDA context on an H100 (out of memory
# at its first kernel load, 2026-12-21): keep a margin.
FRACTION=${FRACTION:-0.8}
here=$(dirname "$0")
. "$here/jax_cache.sh"
jax_cache_in  # one cache for every cell, unpacked and packed once
export JAX_CACHE_NESTED=1
PRESETS=${PRESETS:-}
cells=()  # terrain or terrain:preset
for t in $TERRAINS; do
  if [ -z "$PRESETS" ]; then cells+=("$t"); else for p in $PRESETS; do cells+=("$t:$p"); done; fi
done
n=${#cells[@]}
share=$(awk -v f="$FRACTION" -v n="$n" 'BEGIN { printf "%.3f", f / n }')
logs=$(mktemp -d)
pids=()
for c in "${cells[@]}"; do
  t=${c%%:*}
  name=${c/:/-}  # results-<terrain>[-<preset>]
  if [ "$c" = "$t" ]; then extra=(); else extra=(--presets "${c#*:}"); fi
  TERRAIN=$t XLA_PYTHON_CLIENT_MEM_FRACTION=$share RESULTS=results-$name \
    PACK="$OUT/results-$name.tgz" \
    bash "$here/gpu_experiment.sh" "${extra[@]}" "$@" > "$logs/$name.txt" 2>&1 &
  pids+=($!)
done
i=0
for c in "${cells[@]}"; do
  wait "${pids[$i]}"; echo "cell $c rc=$? (memory share $share)"
  i=$((i + 1))
done
for c in "${cells[@]}"; do
  echo "== $c"; tail -n 8 "$logs/${c/:/-}.txt"  # the cell's name, as above
done
jax_cache_out
