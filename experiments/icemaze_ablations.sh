#!/usr/bin/env bash
# The ablations of configs/train/icemaze_cpu_learns.yaml, one after another, each for ITERATIONS
# iterations (default 60): no curriculum, a feed-forward policy instead of the LSTM, the old gait (no command
# filter, no trunk-level feedback), and the seed's two other rewards. Runs go to runs/icemaze_<name>/.
# Usage: bash experiments/icemaze_ablations.sh [ITERATIONS] [NAME ...]   (RUNS=folder, PY=python override)
set -euo pipefail
cd "$(dirname "$0")/.."; RUNS="${RUNS:-runs}"
iterations="${1:-60}"; shift || true
declare -A overrides=(
  [no_curriculum]="curriculum=[]"
  [mlp]="model.memory=none"
  [no_filter]="env_config.command_filter=off env_config.level_feedback=false"
  [sparse]="reward=sparse"
  [min_distance]="reward=min_distance"
)
names=("$@"); [ ${#names[@]} -gt 0 ] || names=(no_curriculum mlp no_filter sparse min_distance)
for name in "${names[@]}"; do
  run="$RUNS/icemaze_${name}"
  rm -rf "$run"
  # shellcheck disable=SC2086
  MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE "${PY:-.venv/bin/python}" -m pipeline.cli train --quiet \
    --config configs/train/icemaze_cpu_learns.yaml --run "$run" iterations="$iterations" ${overrides[$name]}
done
