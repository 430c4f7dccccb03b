#!/usr/bin/env bash
# ImageNav imitation from stored oracle labels on the CPU-scale task (2-3 rooms, EASY, 100-step episodes, 64 px):
# oracle datasets, behaviour cloning and its ablations, DAgger, PPO fine-tuning of the DAgger policy, the random
# baseline, and the levers measured apart (scene count, labelled-set size, geometry pretraining, MEDIUM). What
# docs/RESULTS.md ("ImageNav from stored oracle labels") reports, step by step. Each step is resumable; the run
# folders are git-ignored. Roughly 2 hours on 2 cores, collection included.
#
#   bash experiments/imagenav_imitation.sh            # all steps
#   STEP=dagger bash experiments/imagenav_imitation.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE
NAVPIPE=(.venv/bin/python -m pipeline.cli)
TASK=(resolution=64 difficulty=easy max_steps=100 layout.min_rooms=2 layout.max_rooms=3)
STEP=${STEP:-all}

step() { [[ $STEP == all || $STEP == "$1" ]]; }

if step collect; then
  # 8000 oracle episodes from 2000 training apartments (scene_split v2), and 200 held-out ones for label accuracy
  "${NAVPIPE[@]}" collect --env imagenav --policy oracle --episodes 8000 --actors 2 --format mcap \
    --out datasets/imagenav_oracle_v2 --seed 1 --episodes-per-shard 100 "${TASK[@]}" scene_split=v2
  "${NAVPIPE[@]}" collect --env imagenav --policy oracle --episodes 200 --actors 2 --format mcap \
    --out datasets/imagenav_oracle_test --split test --seed 2 --episodes-per-shard 100 "${TASK[@]}"
fi
if step bc; then  # BC (mid-level goal fusion); ablations: late fusion, the GRU, blind (then its test eval)
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc.yaml --run runs/imagenav_bc_mid iterations=20
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc_late.yaml --run runs/imagenav_bc_late iterations=12
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc_gru.yaml --run runs/imagenav_bc_gru iterations=5
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc_blind.yaml --run runs/imagenav_bc_blind iterations=4
  "${NAVPIPE[@]}" eval --checkpoint runs/imagenav_bc_blind --split test --episodes 100 --seed 0 \
    --out runs/imagenav_bc_blind/eval-test-v4
fi
if step dagger; then  # DAgger from the mid-fusion BC policy: the mixture plays, the oracle labels every step
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_dagger.yaml --run runs/imagenav_dagger \
    init_from=runs/imagenav_bc_mid/checkpoints/ckpt_000020
fi
if step ppo; then  # PPO fine-tuning of the DAgger policy
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc_ppo.yaml --run runs/imagenav_dagger_ppo \
    init_from=runs/imagenav_dagger
fi
if step baselines; then  # the random policy on the evaluation's 100 episodes (collect seed 0, test split)
  "${NAVPIPE[@]}" collect --env imagenav --policy random --episodes 100 --actors 1 --format mcap \
    --out runs/imagenav_random_test --split test --seed 0 --episodes-per-shard 100 "${TASK[@]}" scene_split=v2
  "${NAVPIPE[@]}" validate runs/imagenav_random_test
fi

# The levers measured apart: BC runs of configs/train/imagenav_cpu_bc.yaml, 10 iterations each. They fit two
# chains side by side, one learner thread each: STEP=scenes then STEP=subsets, and STEP=pairs then STEP=medium.
BC10=(iterations=10 threads=1)
if step scenes; then  # 1000 labelled episodes from v1's 72 training apartments against 1000 from v2's 2000
  "${NAVPIPE[@]}" collect --env imagenav --policy oracle --episodes 1000 --actors 2 --format mcap \
    --out datasets/imagenav_oracle_v1 --seed 1 --episodes-per-shard 100 "${TASK[@]}" scene_split=v1
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc.yaml --run runs/imagenav_bc_v2_1000 "${BC10[@]}" \
    imitation.max_episodes=1000
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc.yaml --run runs/imagenav_bc_v1_1000 "${BC10[@]}" \
    "imitation.datasets=[datasets/imagenav_oracle_v1]" env_config.scene_split=v1
fi
if step subsets; then  # SR against the size of the labelled set: 1000 (above), 3000, and all 7800 episodes
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc.yaml --run runs/imagenav_bc_v2_3000 "${BC10[@]}" \
    imitation.max_episodes=3000
fi
if step pairs; then  # geometry first (no action loss), then the same BC
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_pairs.yaml --run runs/imagenav_pairs threads=1
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc.yaml --run runs/imagenav_bc_from_pairs \
    "${BC10[@]}" init_from=runs/imagenav_pairs/checkpoints/ckpt_000005
fi
if step medium; then  # the same recipe on MEDIUM
  "${NAVPIPE[@]}" collect --env imagenav --policy oracle --episodes 3000 --actors 2 --format mcap \
    --out datasets/imagenav_oracle_medium_v2 --seed 3 --episodes-per-shard 100 resolution=64 difficulty=medium \
    max_steps=100 layout.min_rooms=2 layout.max_rooms=3 scene_split=v2
  "${NAVPIPE[@]}" collect --env imagenav --policy oracle --episodes 200 --actors 2 --format mcap \
    --out datasets/imagenav_oracle_medium_test --split test --seed 2 --episodes-per-shard 100 resolution=64 \
    difficulty=medium max_steps=100 layout.min_rooms=2 layout.max_rooms=3
  "${NAVPIPE[@]}" train --config configs/train/imagenav_cpu_bc_medium.yaml --run runs/imagenav_bc_medium threads=1
fi
