# IceMaze with the progress reward and the categorical HL-Gauss value head: the seed's proposed fix
# ("treat the value function as classification rather than regression").
env: icemaze
reward: progress
iterations: 60
episodes_per_iteration: 8
actors: 1
envs_per_actor: 2
eval_every: 20
eval_episodes: 10
env_config: {max_steps: 120}
model: {hidden_size: 256, critic: state_value, value_head: hl_gauss}
ppo: {ent_coef: 0.1, gae_lambda: 1.0, learning_rate: 3.0e-4}
augment: {mode: none}
