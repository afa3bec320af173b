#!/usr/bin/env bash
# One device call of the experiments command: train (or resume) and evaluate the rows of
# TABLES on TERRAIN within BUDGET seconds of training, then pack the results folder into
# $OUT/results.tgz (records, curves, PAPER.md, and each run directory with only its latest
# checkpoint, so the next call can resume it when `results/runs` is carried back).
#
#   TERRAIN=stairs BUDGET=480 TABLES=main MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) \
#     bash benchmarks/gpu_experiment.sh ppo.num_envs=2048
#
# One ablation cell alone (two blind cells sharing a card trained at 24-26k steps/s each,
# one alone at 47-55k, RESULTS.md 2026-12-24: twice the steps per call), into its own folder as
# gpu_experiment_terrains.sh names it, so a later call resumes it with results-flat-no-link/
# carried:
#
#   TERRAIN=flat BUDGET=420 TABLES=ablations RESULTS=results-flat-no-link \
#     PACK=$OUT/results-flat-no-link.tgz MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) \
#     bash benchmarks/gpu_experiment.sh --presets no-link ppo.num_envs=256 \
#     ppo.num_timesteps=20000000 num_evals=40 env.depth.enabled=false \
#     env.path_obs.lookahead=0,0.5,1
#
# Trailing KEY=VALUE words are TrainConfig overrides for new runs; a resumed run keeps its
# saved config but for the per-call ones (ppo.num_timesteps=N or --timesteps N extends it).
# Repeat the first call's words to resume: without env.depth.enabled=false the call names
# the depth run, not the blind one carried, and starts that afresh (it says so in its log;
# 2026-12-24 lost a call so).
# JAX_CACHE_IN=.snap/jaxcache.tgz carries XLA's compile cache in (benchmarks/jax_cache.sh).
# Every SNAP_EVERY seconds (default 60; 0: never) while the experiments run, $PACK is
# replaced by a whole snapshot (snapshots.sh): a call the device tool kills at its limit
# still returns its log and latest checkpoint.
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
. "$(dirname "$0")/snapshots.sh"
snapshots_start "$RESULTS" "$PACK"
# The budget covers the training call; evaluation (500 trials) follows it.
timeout $((BUDGET + 120)) python -m mjx_biped.experiments $TABLES --terrain "$TERRAIN" \
  --time-budget "$BUDGET" --trials "$TRIALS" --results "$RESULTS" "$@" \
  > "$RESULTS/experiment-$TERRAIN.log" 2>&1
echo "experiments rc=$?" >> "$RESULTS/experiment-$TERRAIN.log"
snapshots_stop
bash "$(dirname "$0")/pack_results.sh" "$RESULTS" "$PACK"
[ -n "${JAX_CACHE_NESTED:-}" ] || jax_cache_out
tail -n 30 "$RESULTS/experiment-$TERRAIN.log"
