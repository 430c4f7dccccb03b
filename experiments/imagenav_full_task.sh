#!/usr/bin/env bash
# ImageNav's full task (3-8 room apartments, every difficulty, 500-step episodes, 64 px, ImageNav-v1's views):
# the data, the relative-pose error by band, the learned agent over the frozen network (BC then DAgger) on that
# task, and its standard-protocol evaluation. Datasets and run folders are git-ignored.
#
#   bash experiments/imagenav_full_task.sh             # all steps
#   STEP=agent bash experiments/imagenav_full_task.sh  # one step: collect, bands, agent, eval, privileged, ppo,
#                                                      # relpose (the network retrained on the full task),
#                                                      # agent_relpose (the agent over that network), swap,
#                                                      # ppo_long (16 more sparse PPO iterations), ppo_big
#                                                      # (20 larger, faster ones), true_sampled (the
#                                                      # privileged agent playing sampled actions), trail
#                                                      # (the trail as an input), strict (a 0.75 m training
#                                                      # success radius), onpolicy (the network trained on
#                                                      # the agent's own frames too), ssl (sparse and dense
#                                                      # PPO with the self-supervised loss: Table 1 rows 8, 6),
#                                                      # top (PPO tuning the encoder's last block, without and
#                                                      # with the self-supervised loss), seed1 (the shipped
#                                                      # sparse PPO again with another seed)
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE
NAVPIPE=(.venv/bin/python -m pipeline.cli)
TASK=(resolution=64 difficulty=any max_steps=500 scene_split=v2)
STEP=${STEP:-all}
TRAIN_EPISODES=${TRAIN_EPISODES:-1500}

step() { [[ $STEP == all || $STEP == "$1" ]]; }
# relpose-agent run runs/NAME from configs/relpose/NAME.yaml, or its --resume when the folder already holds it
agent_run() {
  "${NAVPIPE[@]}" relpose-agent --config "configs/relpose/$1.yaml" --run "runs/$1" --quiet \
    || "${NAVPIPE[@]}" relpose-agent --resume "runs/$1" --quiet
}

if step collect; then
  # Oracle episodes in training apartments (labels and frames), and in the test scenes for held-out figures
  # (drawn episodes, never test-v1's).
  [ -f datasets/imagenav_oracle_full/manifest.json ] || "${NAVPIPE[@]}" collect --env imagenav --policy oracle \
    --episodes "$TRAIN_EPISODES" --actors 2 --format mcap --out datasets/imagenav_oracle_full --seed 11 \
    --episodes-per-shard 50 --no-progress "${TASK[@]}"
  [ -f datasets/imagenav_oracle_full_test/manifest.json ] || "${NAVPIPE[@]}" collect --env imagenav \
    --policy oracle --episodes 150 --actors 2 --format mcap --out datasets/imagenav_oracle_full_test --split test \
    --seed 12 --episodes-per-shard 50 --no-progress "${TASK[@]}"
fi
if step bands; then  # the shipped network's error by true distance band and same room, with shuffled controls
  .venv/bin/python experiments/relpose_bands.py --checkpoint models/imagenav_relpose \
    --dataset datasets/imagenav_oracle_full_test | tee docs/run-records/relpose_bands_full_task.md
fi
if step agent; then  # BC on the oracle's labels, then DAgger, over the frozen network, on the full task
  agent_run agent_full
fi
if step eval; then
  bash experiments/standard_protocol.sh runs/agent_full
fi
if step privileged; then  # the same agent given the true goal vector: estimation against navigation
  agent_run agent_full_true
  bash experiments/standard_protocol.sh runs/agent_full_true
fi
if step ppo; then  # PPO fine-tuning from the imitation agent, sparse and dense reward, equal frames
  for reward in sparse dense; do
    agent_run "agent_full_ppo_$reward"
    bash experiments/standard_protocol.sh "runs/agent_full_ppo_$reward"
  done
fi
if step ssl; then  # the same PPO with the self-supervised loss beside it: Table 1 rows 8 and 6, equal frames
  for reward in sparse dense; do
    agent_run "agent_full_ppo_${reward}_ssl"
    bash experiments/standard_protocol.sh "runs/agent_full_ppo_${reward}_ssl"
  done
fi
if step top; then  # sparse PPO tuning the agent's copy of the encoder's last block, without and with SSL
  for row in top top_ssl; do
    agent_run "agent_full_ppo_sparse_$row"
    bash experiments/standard_protocol.sh "runs/agent_full_ppo_sparse_$row"
  done
fi
if step seed1; then  # the shipped sparse PPO with another seed: the spread of one recipe over two runs
  agent_run agent_full_ppo_sparse_seed1
  bash experiments/standard_protocol.sh runs/agent_full_ppo_sparse_seed1
fi
if step ppo_long; then  # 16 more sparse-reward PPO iterations from the sparse run's last checkpoint
  agent_run agent_full_ppo_sparse_long
  bash experiments/standard_protocol.sh runs/agent_full_ppo_sparse_long
fi
if step ppo_big; then  # 20 more sparse iterations from the same checkpoint: 64 episodes each, learning rate 3e-4
  agent_run agent_full_ppo_sparse_big
  bash experiments/standard_protocol.sh runs/agent_full_ppo_sparse_big
fi
if step true_sampled; then  # the privileged agent's last checkpoint repackaged to play sampled actions
  [ -d runs/agent_full_true_sampled ] || "${NAVPIPE[@]}" relpose-agent \
    --config configs/relpose/agent_full_true_sampled.yaml --run runs/agent_full_true_sampled --quiet
  bash experiments/standard_protocol.sh runs/agent_full_true_sampled
fi
if step relpose; then  # the network retrained on pairs up to 10 m of the full task, played by the shipped controller
  [ -f runs/relpose_full/logs.jsonl ] || "${NAVPIPE[@]}" relpose --config configs/relpose/correlation_full.yaml \
    --run runs/relpose_full --quiet
  [ -d runs/relpose_full_controller ] || "${NAVPIPE[@]}" relpose --package runs/relpose_full \
    --out runs/relpose_full_controller controller.stop_distance=0.6 controller.memory=0.9 controller.escape_turns=9 \
    controller.escape_steps=4 controller.turn_threshold_deg=15
  .venv/bin/python experiments/relpose_bands.py --checkpoint runs/relpose_full \
    --dataset datasets/imagenav_oracle_full_test | tee docs/run-records/relpose_bands_full_task_retrained.md
  bash experiments/standard_protocol.sh runs/relpose_full_controller
fi
if step agent_relpose; then  # the agent of agent_full.yaml over the retrained network
  agent_run agent_full_relpose_full
  bash experiments/standard_protocol.sh runs/agent_full_relpose_full
fi
if step swap; then  # the goal-swap control of the shipped policy and the controller: episode j shows j+210's goal
  [ -f runs/protocol/shipped_goal_swap/results.json ] || "${NAVPIPE[@]}" eval --checkpoint models/imagenav \
    --out runs/protocol/shipped_goal_swap --quiet goal_swap=210
  [ -f runs/protocol/controller_goal_swap/results.json ] || "${NAVPIPE[@]}" eval \
    --checkpoint models/imagenav_relpose --out runs/protocol/controller_goal_swap --quiet goal_swap=210
fi
if step trail; then  # the trail as an input: learned from imitation on, and given to PPO alone (zero weights)
  for run in agent_full_trail agent_full_trail_ppo agent_full_ppo_sparse_trail; do
    agent_run "$run"
  done
  bash experiments/standard_protocol.sh runs/agent_full_trail_ppo runs/agent_full_ppo_sparse_trail
fi
if step strict; then  # sparse PPO with success judged at 0.75 m in training (the test keeps 1 m)
  agent_run agent_full_ppo_sparse_strict
  bash experiments/standard_protocol.sh runs/agent_full_ppo_sparse_strict
fi
if step onpolicy; then  # the network trained on the agent's own frames too, the agent over it, its sparse PPO
  "${NAVPIPE[@]}" relpose --config configs/relpose/correlation_onpolicy.yaml --run runs/relpose_onpolicy --quiet \
    || "${NAVPIPE[@]}" relpose --resume runs/relpose_onpolicy --quiet
  for run in agent_full_onpolicy agent_full_onpolicy_ppo; do
    agent_run "$run"
  done
  bash experiments/standard_protocol.sh runs/agent_full_onpolicy_ppo
fi
