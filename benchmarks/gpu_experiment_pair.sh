#!/usr/bin/env bash
# Two experiments cells side by side on one GPU, in one device call: A's overrides into
# results-a/, B's into results-b/, each process given FRACTION of the GPU's memory. At 1024
# state-only envs one training run leaves most of an H100 idle (the update's minibatches are
# small), so a pair should cost about the device time of one (not yet measured); the
# steps/s each logs are shared-GPU figures, not throughput benchmarks. Packs
# $OUT/results-a.tgz and $OUT/results-b.tgz.
#
# (Blind cells want the path command, or the flat path's first bend ends every walk:
# RESULTS.md, blind_ceiling.py.)
#
#   TERRAIN=flat BUDGET=400 A="ppo.num_envs=1024 env.depth.enabled=false env.path_obs.lookahead=0,0.5,1" \
#     B="ppo.num_envs=1024 env.depth.enabled=false env.path_obs.lookahead=0,0.5,1 ppo.obs_clip=5" \
#     MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) bash benchmarks/gpu_experiment_pair.sh
set -u
: "${OUT:?set OUT to the output folder}"
: "${A?set A to the first cell's TrainConfig overrides (may be empty)}"
: "${B?set B to the second cell's TrainConfig overrides (may be empty)}"
FRACTION=${FRACTION:-0.45}
here=$(dirname "$0")
. "$here/jax_cache.sh"
jax_cache_in  # one cache for every cell, unpacked and packed once
export JAX_CACHE_NESTED=1
# Word splitting of $A and $B is wanted: each is a list of KEY=VALUE words.
# shellcheck disable=SC2086
XLA_PYTHON_CLIENT_MEM_FRACTION=$FRACTION RESULTS=results-a PACK="$OUT/results-a.tgz" \
  bash "$here/gpu_experiment.sh" $A > "$OUT/pair-a.txt" 2>&1 &
pid_a=$!
# shellcheck disable=SC2086
XLA_PYTHON_CLIENT_MEM_FRACTION=$FRACTION RESULTS=results-b PACK="$OUT/results-b.tgz" \
  bash "$here/gpu_experiment.sh" $B > "$OUT/pair-b.txt" 2>&1 &
pid_b=$!
wait "$pid_a"; rc_a=$?
wait "$pid_b"; rc_b=$?
echo "pair: a rc=$rc_a ($A); b rc=$rc_b ($B)"
jax_cache_out
tail -n 12 "$OUT/pair-a.txt" "$OUT/pair-b.txt"
