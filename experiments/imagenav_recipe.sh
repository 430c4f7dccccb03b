#!/usr/bin/env bash
# ImageNav's whole recipe from an empty datasets/, on the standard protocol's task (3-8 room apartments, every
# difficulty, 500-step episodes): the oracle's episodes, the relative-pose network, the agent over it by BC and
# DAgger, PPO fine-tuning with the sparse reward, and the standard-protocol evaluation. Every stage is one
# navpipe command that resumes exactly after a kill: run the script again and it goes on where it stopped.
#
#   bash experiments/imagenav_recipe.sh
#
# Stage times, the script run end to end from an empty datasets/ on the 2-core CPU with 1-3 other runs on the
# cores (docs/RESULTS.md, "ImageNav under the standard protocol"): collect 4 min, network 19 min (900 steps), BC +
# DAgger 22 min, PPO 24 min, evaluation 10 min: about 80 minutes. It ended at SR 0.66 / SPL 0.56.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE
NAVPIPE=(.venv/bin/python -m pipeline.cli)
# Each stage's start and the minutes since the script started, so a run's log gives every stage's wall time.
stage() { echo "[recipe] $(date -u +%H:%M:%S) +$((SECONDS / 60)) min: $*"; }

stage "1. collect"
# 1. the data: oracle episodes in training apartments (labels, frames) and in the test scenes (held-out figures)
STEP=collect bash experiments/imagenav_full_task.sh
stage "2. relative-pose network"
# 2. the relative-pose network on pairs up to 10 m of those episodes
"${NAVPIPE[@]}" relpose --config configs/relpose/correlation_full.yaml --run runs/relpose_full --quiet \
  || "${NAVPIPE[@]}" relpose --resume runs/relpose_full --quiet
stage "3. BC + DAgger"
# 3. the agent over it: behaviour cloning on the oracle's labels, then DAgger
"${NAVPIPE[@]}" relpose-agent --config configs/relpose/agent_full_relpose_full.yaml \
  --run runs/agent_full_relpose_full --quiet \
  || "${NAVPIPE[@]}" relpose-agent --resume runs/agent_full_relpose_full --quiet
stage "4. PPO"
# 4. PPO fine-tuning from the last imitation checkpoint, the paper's sparse reward
"${NAVPIPE[@]}" relpose-agent --config configs/relpose/agent_full_relpose_full_ppo.yaml \
  --run runs/agent_full_relpose_full_ppo --quiet \
  || "${NAVPIPE[@]}" relpose-agent --resume runs/agent_full_relpose_full_ppo --quiet
stage "5. standard protocol"
# 5. the standard protocol (test-v1, 420 episodes)
bash experiments/standard_protocol.sh runs/agent_full_relpose_full_ppo
stage "done"
