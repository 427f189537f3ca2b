# SAC, 2 UAVs, worst-case evader (the second algorithm; not shipped as a model).
algo: sac
n_envs: 8
n_timesteps: 3.0e5
normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
checkpoint_freq: 50000
policy: MlpPolicy
policy_kwargs: {net_arch: [64, 64], activation_fn: relu}
buffer_size: 200000
batch_size: 256
learning_starts: 2000
train_freq: 1
gradient_steps: 1
gamma: 0.98
learning_rate: 3.0e-4
env: {n_uavs: 2, evader: worst_case}
