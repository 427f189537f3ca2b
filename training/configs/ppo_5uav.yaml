# PPO, 5 UAVs, worst-case evader: the shipped `ppo_5uav_worst_case` model.
algo: ppo
n_envs: 8             # 40 sub-envs share the policy
n_timesteps: 16.0e6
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
  n_uavs: 5
  evader: worst_case
  safety_distance: 500.0
  sep_penalty: 10.0
  collision_penalty: 100.0
