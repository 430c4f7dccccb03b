# correlation_full.yaml's network trained on the learned agent's own frames too: besides the oracle's episodes, the
# episodes the agent played in the training apartments (DAgger's and two PPO runs', made by STEP=agent and STEP=ppo
# of experiments/imagenav_full_task.sh). The oracle walks the shortest path, facing where it goes; the agent
# stands in corners, faces walls and wanders rooms away, and there the shipped network's bearing error on its own
# episodes is about twice the oracle's (43 degrees at 3-5 m against 25). Every third frame of each episode.
datasets: [datasets/imagenav_oracle_full, runs/agent_full/dagger, runs/agent_full_ppo_sparse/ppo,
           runs/agent_full_ppo_dense/ppo]
frame_stride: 3
eval_dataset: datasets/imagenav_oracle_full_test
fusion: correlation
scenes_per_batch: 8
frames_per_scene: 24
band: [0.0, 10.0]
max_distance: 10.0
distance_bins: 40
eval_band: [1.0, 10.0]
eval_pairs: 3000
minutes: 0  # no wall-clock budget: a step budget gives the same network on any machine and under any load
max_steps: 900  # what 25 minutes gave on the 2 idle cores
eval_every: 100
learning_rate: 1.0e-3
threads: 2
