# PPO, 10 UAVs from the swarm start (one UAV per 250 m x 250 m), a mix of evader modes (half
# the scenario copies worst_case, half random_heading), the reciprocal shield in the loop,
# k_neighbors = 9 (the shield needs every other UAV in the observation): the file behind the
# shipped `ppo_10uav_mixed` model; the command (behaviour cloning of the shielded u*, then
# PPO: --bc-steps, --bc-teacher, --shield, --total-timesteps) is in docs/training.md.
algo: ppo
n_envs: 8             # 4 worst_case + 4 random_heading copies; 80 sub-envs share the policy
n_timesteps: 1.0e6
evaders: [worst_case, random_heading]
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
checkpoint_freq: 200000
policy: MlpPolicy
policy_kwargs: {net_arch: [64, 64], activation_fn: tanh}
n_steps: 64           # 80 x 64 = 5120 agent-steps per rollout
batch_size: 1024
n_epochs: 5
gamma: 0.98
gae_lambda: 0.95
learning_rate: 5.0e-5   # fine-tuning a cloned policy: keep close to the teacher
clip_range: 0.2
ent_coef: 0.0
env:
  n_uavs: 10
  k_neighbors: 9
  scenario: swarm
  safety_distance: 500.0
  sep_penalty: 10.0
  collision_penalty: 100.0
