#!/usr/bin/env bash
# The fast acting path and the confidence-weighted goal memory: their data, the measurements behind
# docs/RESULTS.md "Finding the goal beyond the room" and docs/BENCHMARKS.md "Acting at the renderer's speed".
# Datasets and run folders are git-ignored; the tables are written to docs/run-records/.
#
#   bash experiments/goal_memory.sh                 # all steps
#   STEP=bands bash experiments/goal_memory.sh      # one step:
#     collect  oracle episodes at low detail in training apartments (the error model's fit, imitation) and in the
#              test scenes at both details (the same seeds: the same paths, other pixels)
#     bands    the frozen network's error by band on the same oracle paths at full and at low detail
#     shipped  the shipped agent on val-v1 and test-v1 at low detail (its own episodes, for the memory tables)
#     memory   the reliability and calibration tables and fused-versus-single-shot by band, on val-v1 and test-v1
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE
NAVPIPE=(.venv/bin/python -m pipeline.cli)
TASK=(resolution=64 difficulty=any max_steps=500 scene_split=v2)
STEP=${STEP:-all}
TRAIN_EPISODES=${TRAIN_EPISODES:-1500}
mkdir -p docs/run-records

step() { [[ $STEP == all || $STEP == "$1" ]]; }
oracle() {  # oracle DATASET SPLIT SEED EPISODES DETAIL
  [ -f "datasets/$1/manifest.json" ] || "${NAVPIPE[@]}" collect --env imagenav --policy oracle --episodes "$4" \
    --actors 2 --format mcap --out "datasets/$1" --split "$2" --seed "$3" --episodes-per-shard 50 --no-progress \
    "${TASK[@]}" geom_detail="$5"
}

if step collect; then
  oracle imagenav_oracle_full_low train 11 "$TRAIN_EPISODES" low
  oracle imagenav_oracle_full_test_low test 12 150 low
  oracle imagenav_oracle_full_test test 12 150 full
fi
if step bands; then
  for detail in full low; do
    suffix=$([ $detail = low ] && echo _low || true)
    .venv/bin/python experiments/relpose_bands.py --checkpoint models/imagenav_relpose \
      --dataset "datasets/imagenav_oracle_full_test$suffix" | tee "docs/run-records/relpose_bands_detail_$detail.md"
  done
fi
if step shipped; then
  for protocol in validation standard; do
    out=runs/eval/imagenav-low-$protocol
    [ -f "$out/results.json" ] || "${NAVPIPE[@]}" eval --checkpoint models/imagenav --out "$out" --quiet \
      protocol=$protocol geom_detail=low
  done
fi
if step memory; then
  for protocol in validation standard; do
    .venv/bin/python experiments/goal_memory_bands.py --fit datasets/imagenav_oracle_full_low \
      --dataset "runs/eval/imagenav-low-$protocol/dataset" --model-out runs/goal_memory/error_model.json \
      | tee "docs/run-records/goal_memory_bands_$protocol.md"
  done
fi
