#!/usr/bin/env bash
# Issue 8's GPU speed measurements in one device call of at most 10 minutes: end-to-end
# training throughput with depth at 4096 and 8192 envs beside the raw env and Brax's
# humanoid, the step profile at 8192 (PPO update and its levers included), the depth
# camera's cost (issue 5), bfloat16 networks, the solver-iteration candidates of the
# physics sweep, and issue 2's environment throughput rows beside Brax's humanoid. Run from
# the repo root on the GPU machine, after the preamble of ../shared/device/README.md, with
# OUT set (the device tool's output folder) and MJX_BIPED_COMMIT set to the commit being
# measured:
#
#   MJX_BIPED_COMMIT=$(git rev-parse --short HEAD) bash benchmarks/gpu_speed.sh
#   STAGES="profile physics" TOTAL=300 bash benchmarks/gpu_speed.sh   # a part of it
#
# STAGES (default all, run in this order): train profile depth bf16 physics env. ENV_BATCHES
# (default "8192 4096 1024") sets the env stage's batch sizes. Each stage
# gets its own limit, cut to what is left of TOTAL (s, the whole call); a stage with under
# MIN_STAGE s left is skipped. Every benchmark here writes its JSON after each row, so a
# stage cut off at its limit still returns the rows it finished. The work folder is packed
# into $OUT/gpu_speed.tgz after every stage.
set -u
: "${OUT:?set OUT to the output folder}"
START=$(date +%s)
RESULT=$OUT
OUT=${WORK:-/tmp/gpu_speed}
mkdir -p "$OUT" && rm -f "$OUT/stages.txt"
TOTAL=${TOTAL:-570}
STAGES=${STAGES:-train profile depth bf16 physics env}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
echo "commit ${MJX_BIPED_COMMIT:-unknown}  date $(date -u +%F)" >> "$OUT/gpu.txt"
pack() {  # atomically: a half-written archive never replaces the last whole one
  echo "$1 rc=$2 at $(( $(date +%s) - START )) s" >> "$OUT/stages.txt"
  tar czf "$RESULT/.pack.tgz" -C "$(dirname "$OUT")" "$(basename "$OUT")" \
    && mv "$RESULT/.pack.tgz" "$RESULT/gpu_speed.tgz"
  cp "$OUT/stages.txt" "$RESULT/"
}
stage() {  # stage NAME LIMIT COMMAND...: run it if asked for and if time is left, then pack
  local name=$1 limit=$2
  shift 2
  case " $STAGES " in *" $name "*) ;; *) return 0 ;; esac
  local left=$(( TOTAL - ($(date +%s) - START) ))
  if [ "$left" -lt "${MIN_STAGE:-60}" ]; then
    echo "$name skipped: ${left} s left" >> "$OUT/stages.txt"
    return 0
  fi
  [ "$left" -lt "$limit" ] && limit=$left
  timeout "$limit" "$@" > "$OUT/$name.log" 2>&1
  pack "$name" $?
}

# 1. PPO training with the depth camera (stairs, full curriculum), env steps per second with
#    the updates included, and in the same process the raw env and Brax's humanoid.
#    8192 first (the aim's batch size); each batch size costs about three minutes, compiles
#    mostly (training, its evaluation, the raw env with depth, the humanoid).
stage train "${TRAIN_LIMIT:-420}" python benchmarks/train_throughput.py --batch 8192 4096 \
  --json "$OUT/train_throughput_gpu.json"
# 2. Where the step time goes at 8192 envs (physics parts, depth, policy, PPO update), and
#    the PPO update's levers (it was 68% of a training step at c57d73a): bfloat16, a cheaper
#    CNN that keeps where things are (stride 2 throughout, flattened), 4x larger minibatches
#    (the same data per round), half the updates per batch, and all of them together.
BF16="ppo.network_dtype=bfloat16"
CNN="ppo.cnn.strides=2,2,2 ppo.cnn.pool=none"
BIG="ppo.batch_size=1024 ppo.num_minibatches=8"
stage profile "${PROFILE_LIMIT:-360}" python benchmarks/profile_step.py --batch 8192 \
  --update-setting "" --update-setting "$BF16" --update-setting "$CNN" \
  --update-setting "$BIG" --update-setting "ppo.num_updates_per_batch=2" \
  --update-setting "$BF16 $CNN $BIG" --json "$OUT/profile_gpu.json"
# 3. The depth camera's cost at 8192 envs (issue 5's aim: at most +25% of the env step):
#    one banded image at 24, 32 and 40 samples, each without and with the crossing window
#    (depth.march_segments=8; on an H100 it cost 5.3 ms more per image, RESULTS.md
#    2026-12-23), then the training wrapper without and with depth at the default march,
#    then again at 32 samples without the window, the cheaper march (its blind row repeats
#    the first's: the noise between two runs).
stage depth "${DEPTH_LIMIT:-300}" bash -c 'python benchmarks/depth_march.py --terrain stairs \
  --samples 24 32 40 --segments 0 8 --band on --poses 1 --batch 8192 \
  --json "$0/depth_march_gpu.json" ; \
  python benchmarks/throughput.py --batch 8192 --steps 120 --repeats 3 --no-raw \
  --no-humanoid --json "$0/throughput_depth_gpu.json" ; \
  python benchmarks/throughput.py --batch 8192 --steps 120 --repeats 3 --no-raw \
  --no-humanoid --json "$0/throughput_depth32_gpu.json" depth.march_samples=32' "$OUT"
# 4. The same training with bfloat16 networks (float32 parameters): its effect on throughput.
stage bf16 "${BF16_LIMIT:-130}" python benchmarks/train_throughput.py \
  ppo.network_dtype=bfloat16 --batch 8192 --no-compare --json "$OUT/train_throughput_bf16.json"
# 5. The solver-iteration candidates from the CPU sweep (RESULTS.md), against the reference.
stage physics "${PHYSICS_LIMIT:-240}" python benchmarks/physics_settings.py --setting "" \
  --setting "sim.solver_iterations=2" --setting "sim.solver_iterations=1" \
  --json "$OUT/physics_settings_gpu.json"
# 6. Environment steps per second (training wrapper) at issue 2's three batch sizes, each
#    beside Brax's humanoid: six compiles (about 40 s ours, 14 s the humanoid's).
#    ENV_BATCHES picks some of them (e.g. "1024", the row an earlier call did not reach).
stage env "${ENV_LIMIT:-240}" python benchmarks/throughput.py --batch ${ENV_BATCHES:-8192 4096 1024} \
  --steps 120 --repeats 3 --no-raw --no-depth --json "$OUT/throughput_gpu.json"
cat "$OUT/stages.txt"
tail -n 15 "$OUT"/*.log
