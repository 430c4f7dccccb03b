#!/usr/bin/env bash
# ImageNav by relative pose, end to end on the CPU-scale task (2-3 rooms, EASY, 100-step episodes, 64 px,
# ImageNav-v1's 90-degree views): what docs/RESULTS.md ("ImageNav by relative pose") reports, step by step.
# The run folders and datasets are git-ignored.
#
#   bash experiments/imagenav_relpose.sh            # all steps
#   STEP=relpose bash experiments/imagenav_relpose.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE
NAVPIPE=(.venv/bin/python -m pipeline.cli)
TASK=(resolution=64 difficulty=easy max_steps=100 layout.min_rooms=2 layout.max_rooms=3)
STEP=${STEP:-all}
SEEDS=${SEEDS:-"0 7"}

step() { [[ $STEP == all || $STEP == "$1" ]]; }

if step collect; then
  # Training frames: 8000 oracle episodes in scene_split v2's 2000 training apartments. Held-out frames: 400
  # oracle episodes in the 14 test scenes (two collects of 200: the held-out relative-pose pairs need the 400).
  "${NAVPIPE[@]}" collect --env imagenav --policy oracle --episodes 8000 --actors 2 --format mcap \
    --out datasets/imagenav_oracle_v2 --seed 1 --episodes-per-shard 100 "${TASK[@]}" scene_split=v2
  for _ in 1 2; do
    "${NAVPIPE[@]}" collect --env imagenav --policy oracle --episodes 200 --actors 2 --format mcap \
      --out datasets/imagenav_oracle_test --split test --seed 2 --episodes-per-shard 100 "${TASK[@]}"
  done
fi
if step relpose; then  # the relative-pose network, correlation fusion, 40 minutes on both cores
  "${NAVPIPE[@]}" relpose --config configs/relpose/correlation.yaml --run runs/relpose_correlation
fi
if step fusions; then  # late, mid and correlation fusion at equal wall time (10 minutes, one thread each, run together)
  for fusion in late mid correlation; do
    "${NAVPIPE[@]}" relpose --config configs/relpose/correlation.yaml --run "runs/relpose_${fusion}_10min" \
      fusion=$fusion minutes=10 threads=1 max_episodes=2000 eval_every=25 &
  done
  wait
fi
if step tune; then  # the controller's thresholds, on training scenes only
  .venv/bin/python experiments/relpose_controller.py --policy true --episodes 100
  .venv/bin/python experiments/relpose_controller.py --policy runs/relpose_correlation --episodes 100
fi
if step agent; then  # (b): the learned policy over the frozen network, behaviour cloning then 3 DAgger iterations
  "${NAVPIPE[@]}" relpose-agent --config configs/relpose/agent.yaml --run runs/relpose_agent
  for seed in $SEEDS; do
    "${NAVPIPE[@]}" eval --checkpoint runs/relpose_agent/checkpoints/ckpt_000003 --split test --episodes 100 \
      --seed "$seed" --out "runs/eval_relpose_agent_test_s$seed"
  done
fi
if step eval; then  # held-out EASY test episodes, two seeds; MEDIUM beside (not a target)
  for seed in $SEEDS; do
    "${NAVPIPE[@]}" eval --checkpoint models/imagenav_relpose --split test --episodes 100 --seed "$seed" \
      --out "runs/eval_relpose_test_s$seed"
    "${NAVPIPE[@]}" collect --env imagenav --policy pose-controller --episodes 100 --actors 2 --format mcap \
      --out "runs/eval_true_pose_test_s$seed" --split test --seed "$seed" "${TASK[@]}" scene_split=v2
    "${NAVPIPE[@]}" validate "runs/eval_true_pose_test_s$seed"
  done
  "${NAVPIPE[@]}" eval --checkpoint models/imagenav_relpose --split test --episodes 100 --seed 0 \
    --out runs/eval_relpose_test_medium difficulty=medium
fi
