# IceMaze, seed reward "sparse", at the seed's scale: 480x640 RGB, 720x1280 depth, 250-step trajectories,
# 1M steps (the seed's runs). The seed's critic sees only the goal heuristic, heading and action.
env: icemaze
reward: sparse
iterations: 500
episodes_per_iteration: 8
actors: 8
envs_per_actor: 1
eval_every: 50
eval_episodes: 40
env_config: {max_steps: 250, rgb_height: 480, rgb_width: 640, depth_height: 720, depth_width: 1280}
model: {hidden_size: 256, critic: seed, value_head: scalar}
ppo: {ent_coef: 0.1, gae_lambda: 1.0}
augment: {mode: none}
