# PPO, 2 UAVs, worst-case evader: the shipped `ppo_2uav_worst_case` model.
# rl-baselines3-zoo style; plain YAML data (yaml.safe_load), nothing is eval-ed.
algo: ppo
n_envs: 16            # scenario copies; 32 sub-envs share the policy
n_timesteps: 24.0e6   # agent-steps (about 20 min here)
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
checkpoint_freq: 1000000
policy: MlpPolicy
policy_kwargs: {net_arch: [64, 64], activation_fn: tanh}
n_steps: 128
batch_size: 1024
n_epochs: 5
gamma: 0.98
gae_lambda: 0.95
learning_rate: 3.0e-4
clip_range: 0.2
ent_coef: 0.0
# reward shaping (env config fields, recorded in the run's config.yaml): a wider and
# stiffer separation penalty than the env's defaults (200 m, 1, 10)
env:
  n_uavs: 2
  evader: worst_case
  safety_distance: 500.0
  sep_penalty: 10.0
  collision_penalty: 100.0
