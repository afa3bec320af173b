#!/usr/bin/env bash
# One device call of train.py into RESULTS/runs/RUN: a new run, a fork of a committed one
# (--init-from, e.g. under a changed curriculum rule), or its --resume; then an evaluation
# of the run's latest checkpoint (TRIALS at d10, guide off), and RESULTS packed into $PACK
# with only the latest checkpoint, so the next call can resume it with RESULTS carried.
# The experiments command (gpu_experiment.sh) trains only its own presets from scratch;
# this is for what it cannot start. Run from the repo root after the device preamble:
#
#   RESULTS=results-steps-streak2 RUN=steps/streak2-s0 BUDGET=440 TRIALS=128 \
#     PACK=$OUT/results-steps-streak2.tgz MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) \
#     bash benchmarks/gpu_train.sh --terrain steps --init-from benchmarks/policies/steps_43M \
#     init.levels=true env.curriculum.successes_to_advance=2 --timesteps 60000000 \
#     ppo.num_envs=256 num_evals=30
#   ... or a fork that keeps every setting of its source but the ones named (train.py
#   --same-settings; without it a fork takes the defaults and must restate them all):
#   RESULTS=results-steps-foothold RUN=steps/foothold-s0 ... bash benchmarks/gpu_train.sh \
#     --init-from benchmarks/policies/steps_pathcmd_32M --same-settings init.levels=true \
#     env.rewards.foothold_w=-0.2 --timesteps 30000000 num_evals=15
#   ... the next call, with RESULTS carried: bash benchmarks/gpu_train.sh --resume
#   ... or on a fresh checkout, from the run as committed (no results folder carried):
#   SEED_FROM=benchmarks/policies/steps_linerew_36M RESULTS=... RUN=... bash benchmarks/gpu_train.sh --resume
#
# SEED_FROM (a committed run folder: config.json and checkpoints/) is copied to
# RESULTS/runs/RUN when that is missing, so a later session resumes a run from the
# checkout alone; when RESULTS/runs/RUN exists (carried) it is left as it is.
# Every word goes to train.py (which adds --run-dir, --no-progress and --time-budget).
# Snapshots as gpu_experiment.sh's (snapshots.sh); JAX_CACHE_IN as there (jax_cache.sh).
set -u
: "${OUT:?set OUT to the output folder}"
: "${RESULTS:?set RESULTS to the results folder (carried between calls)}"
: "${RUN:?set RUN to the run under RESULTS/runs, e.g. steps/streak2-s0}"
BUDGET=${BUDGET:-440}
TRIALS=${TRIALS:-128}
PACK=${PACK:-$OUT/$(basename "$RESULTS").tgz}
run_dir=$RESULTS/runs/$RUN
log=$RESULTS/train-$(echo "$RUN" | tr / -).log
seed_run=0  # 1: copy SEED_FROM into place, once the folders exist
if [ -n "${SEED_FROM:-}" ] && [ ! -e "$run_dir" ]; then  # checked before anything is written
  if [ ! -f "$SEED_FROM/config.json" ] || [ ! -d "$SEED_FROM/checkpoints" ]; then
    echo "SEED_FROM=$SEED_FROM is not a run folder (it needs config.json and checkpoints/)" >&2
    exit 2
  fi
  seed_run=1
fi
mkdir -p "$(dirname "$run_dir")"
if [ "$seed_run" = 1 ]; then
  cp -r "$SEED_FROM" "$run_dir" && echo "seeded $run_dir from $SEED_FROM" >> "$log"
fi
. "$(dirname "$0")/jax_cache.sh"
jax_cache_in
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>&1
  echo "commit ${MJX_BIPED_COMMIT:-unknown}  date $(date -u +%F)"; } >> "$RESULTS/gpu.txt"
. "$(dirname "$0")/snapshots.sh"
snapshots_start "$RESULTS" "$PACK"
# The budget covers the training (compile included); the evaluation follows it.
start=$(date +%s)
timeout $((BUDGET + 120)) python train.py --run-dir "$run_dir" --no-progress \
  --time-budget "$BUDGET" "$@" >> "$log" 2>&1
echo "train rc=$? in $(( $(date +%s) - start )) s" >> "$log"
snapshots_stop
start=$(date +%s)
timeout 150 python eval.py "$run_dir" --trials "$TRIALS" \
  --json "$RESULTS/eval-$(echo "$RUN" | tr / -)-$(date -u +%H%M%S).json" >> "$log" 2>&1
echo "eval rc=$? in $(( $(date +%s) - start )) s" >> "$log"
bash "$(dirname "$0")/pack_results.sh" "$RESULTS" "$PACK"
jax_cache_out
tail -n 30 "$log"
