"""PPO hyperparameters for rl-zoo3 (``--conf-file uav_pursuit_env.zoo.ppo``), per Gymnasium id.

Observations and rewards are normalised (``VecNormalize``): the observation box is
unbounded and the reward ``-(d / 1 km)^2`` spans orders of magnitude. ``n_timesteps``
counts env-steps; an episode is 100 steps (200 s). Not tuned: a starting point.
"""

_PPO = {
    "n_envs": 8,
    "n_timesteps": 1.0e6,
    "policy": "MlpPolicy",
    "normalize": "dict(norm_obs=True, norm_reward=True, clip_obs=10.0)",
    "n_steps": 256,
    "batch_size": 256,
    "n_epochs": 10,
    "gamma": 0.98,
    "gae_lambda": 0.95,
    "learning_rate": 3.0e-4,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "policy_kwargs": "dict(net_arch=[64, 64], activation_fn=nn.Tanh)",
}

hyperparams = {
    "uav_pursuit/UAVTrack-v0": dict(_PPO),
    "uav_pursuit/UAVTrackRandom-v0": dict(_PPO),
}
