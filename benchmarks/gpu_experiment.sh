#!/usr/bin/env bash
# One device call of the experiments command: train (or resume) and evaluate the rows of
# TABLES on TERRAIN within BUDGET seconds of training, then pack the results folder into
# $OUT/results.tgz (records, curves, PAPER.md, and each run directory with only its latest
# checkpoint, so the next call can resume it when `results/runs` is carried back).
#
#   TERRAIN=stairs BUDGET=480 TABLES=main MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) \
#     bash benchmarks/gpu_experiment.sh ppo.num_envs=2048
#
# Trailing KEY=VALUE words are TrainConfig overrides for new runs; a resumed run keeps its
# saved config but for the per-call ones (ppo.num_timesteps=N or --timesteps N extends it).
# JAX_CACHE_IN=.snap/jaxcache.tgz carries XLA's compile cache in (benchmarks/jax_cache.sh).
set -u
: "${OUT:?set OUT to the output folder}"
TERRAIN=${TERRAIN:-stairs}
BUDGET=${BUDGET:-480}
TABLES=${TABLES:-main}
TRIALS=${TRIALS:-500}
RESULTS=${RESULTS:-results}
PACK=${PACK:-$OUT/results.tgz}  # where the packed results folder goes
mkdir -p "$RESULTS"
. "$(dirname "$0")/jax_cache.sh"
[ -n "${JAX_CACHE_NESTED:-}" ] || jax_cache_in
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$RESULTS/gpu.txt" 2>&1
# The budget covers the training call; evaluation (500 trials) follows it.
timeout $((BUDGET + 120)) python -m mjx_biped.experiments $TABLES --terrain "$TERRAIN" \
  --time-budget "$BUDGET" --trials "$TRIALS" --results "$RESULTS" "$@" \
  > "$RESULTS/experiment-$TERRAIN.log" 2>&1
echo "experiments rc=$?" >> "$RESULTS/experiment-$TERRAIN.log"
bash "$(dirname "$0")/pack_results.sh" "$RESULTS" "$PACK"
[ -n "${JAX_CACHE_NESTED:-}" ] || jax_cache_out
tail -n 30 "$RESULTS/experiment-$TERRAIN.log"
