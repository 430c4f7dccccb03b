#!/usr/bin/env bash
# One GPU machine, <= 8 minutes: Warp and GL render/env throughput, the learner, and a short training run, all
# written to one results folder. Usage:
#   bash bench/gpu/run.sh [OUT]            # on the GPU machine (after scripts/setup.sh); OUT: outputs/gpu-bench-<time>
#   TINY=1 DEVICE=cpu bash bench/gpu/run.sh OUT   # the CPU smoke test at tiny sizes (tests/test_gpu_script.py)
#   SKIP="learner train" ...                       # leave steps out (names: warp gl learner train)
# Needs beyond torch and numpy only what setup.sh installs (the [warp] extra: mujoco-warp, warp-lang ~150 MB).
# Each step has its own time limit; a step that fails or runs out of time is listed in OUT/failures.txt and the
# others still run. OUT/summary.md gathers every table.
set -uo pipefail
cd "$(dirname "$0")/../.."
OUT="${1:-outputs/gpu-bench-$(date +%Y%m%d-%H%M%S)}"
PY="${PY:-.venv/bin/python}"
export MUJOCO_GL="${MUJOCO_GL:-egl}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}" OMP_WAIT_POLICY=PASSIVE
if [ -z "${DEVICE:-}" ]; then
  if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then DEVICE=cuda; else DEVICE=cpu; fi
fi
CORES="$(nproc)"
mkdir -p "$OUT"
: > "$OUT/failures.txt"

if [ -n "${TINY:-}" ]; then  # seconds of work per step: the script's plumbing, not its numbers
  WARP_SIZES="4 8"; GL_SIZES="2"; GL_PROCS="1 2"; SECONDS_PER_CASE=0.5; RES=16
  LEARNER_ARGS="--episodes 2 --max-steps 4 --resolution 64 --rounds 1 --trio-passes 1 --resnet-episodes 2 --no-thread-table --quiet"
  TRAIN_OVERRIDES="iterations=1 episodes_per_iteration=2 actors=1 envs_per_actor=2 eval_every=0 eval_episodes=2 env_config.max_steps=6"
  LIMIT_RENDER=120; LIMIT_GL=120; LIMIT_LEARNER=240; LIMIT_TRAIN=240
  TRAIN_RENDERER="${TRAIN_RENDERER:-warp}"  # exercise the Warp path end to end
else
  WARP_SIZES="1024 2048 4096 8192"; GL_SIZES="64"; GL_PROCS="$CORES"; SECONDS_PER_CASE=8; RES=64
  LEARNER_ARGS="--episodes 16 --rounds 2 --no-thread-table --quiet"
  TRAIN_OVERRIDES="iterations=3 episodes_per_iteration=$((4 * CORES)) actors=$CORES envs_per_actor=4 eval_every=0 eval_episodes=8"
  LIMIT_RENDER=150; LIMIT_GL=90; LIMIT_LEARNER=90; LIMIT_TRAIN=120
  # The actors play single envs, whose Warp renderer runs on the CPU; GL through NVIDIA's EGL uses the GPU.
  TRAIN_RENDERER="${TRAIN_RENDERER:-gl}"
fi

step() {  # step NAME LIMIT COMMAND...: run with a time limit, log to OUT/NAME.log, note failures
  local name="$1" limit="$2"; shift 2
  local start=$SECONDS
  case " ${SKIP:-} " in *" $name "*) echo "== $name: skipped (SKIP)" | tee -a "$OUT/steps.log"; return;; esac
  echo "== $name (limit ${limit}s): $*" | tee -a "$OUT/steps.log"
  if ! timeout --kill-after=10 "$limit" "$@" > "$OUT/$name.log" 2>&1; then
    echo "$name: failed or timed out after $((SECONDS - start))s (see $name.log)" | tee -a "$OUT/failures.txt"
  fi
  echo "   $name took $((SECONDS - start))s" | tee -a "$OUT/steps.log"
}

{
  echo "date: $(date -Is)"; echo "host: $(hostname), $CORES CPUs, DEVICE=$DEVICE, TINY=${TINY:-}"
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>/dev/null || echo "gpu: none found"
  "$PY" -c 'import torch, mujoco; print("torch", torch.__version__, "cuda", torch.cuda.is_available(), "mujoco", mujoco.__version__)'
  "$PY" -c 'import warp, mujoco_warp; print("warp", warp.__version__, "mujoco_warp ok")' 2>&1 | tail -1
} > "$OUT/machine.txt" 2>&1

# 1. Warp on the device: bare batched render and the whole vector-env step, N worlds in one process.
step warp "$LIMIT_RENDER" "$PY" bench/bench_warp.py --renderers warp --device "$DEVICE" --sizes $WARP_SIZES \
  --procs 1 --seconds "$SECONDS_PER_CASE" --resolution "$RES" --json "$OUT/warp.json"
# 2. MuJoCo's GL renderer through EGL (NVIDIA's on a GPU machine), one process per CPU core: the path without Warp.
step gl "$LIMIT_GL" "$PY" bench/bench_warp.py --renderers gl gl-low --sizes $GL_SIZES --procs $GL_PROCS \
  --seconds "$SECONDS_PER_CASE" --resolution "$RES" --json "$OUT/gl.json"
# 3. Learner frames/s (the learner's own benchmark: small CNN, the paper's 4 epochs x 2 minibatches), the learner
#    on DEVICE (cuda where nvidia-smi finds a GPU; its table names the device).
step learner "$LIMIT_LEARNER" "$PY" bench/bench_learner.py $LEARNER_ARGS --threads "$CORES" --device "$DEVICE"
# 4. A short training run of the CPU-scale config, scaled to this machine's cores, its learner on DEVICE.
step train "$LIMIT_TRAIN" "$PY" -m pipeline.cli train --config configs/train/cpu_row8_sparse_ssl.yaml \
  --run "$OUT/train-run" $TRAIN_OVERRIDES env_config.renderer="$TRAIN_RENDERER" device="$DEVICE"

"$PY" bench/gpu/summarize.py "$OUT" > "$OUT/summary.md"
echo "results: $OUT (summary.md); failures: $(wc -l < "$OUT/failures.txt")"
[ ! -s "$OUT/failures.txt" ]
