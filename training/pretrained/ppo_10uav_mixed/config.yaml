env:
  n_uavs: 10
  k_neighbors: 9
  sensing_range: .inf
  v_min: 20.0
  v_max: 40.0
  r_min: 400.0
  ux_min: -1.0
  ux_max: 10.0
  uy_min: -2.0
  uy_max: 2.0
  dims: 2
  continuous_actions: true
  w_max: 16.666666666666668
  evader: worst_case
  horizon_dt: 2.0
  dt: 2.0
  max_cycles: 100
  scenario:
    name: swarm
    spacing: 250.0
  init_speed: 25.0
  reward_distance_scale: 1000.0
  safety_distance: 500.0
  sep_penalty: 10.0
  collision_penalty: 100.0
  collision_distance: 20.0
  terminate_on_collision: false
  obs_pos_scale: 1000.0
  obs_vel_scale: 40.0
  render_size: 400
  render_view: 1500.0
  obs_noise_target_pos: 0.0
  obs_noise_target_vel: 0.0
  obs_noise_neighbor_pos: 0.0
  obs_noise_neighbor_vel: 0.0
  obs_dropout: 0.0
  obs_delay: 0
hyperparams:
  n_envs: 8
  n_timesteps: 400000
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
  checkpoint_freq: 50000
  policy: MlpPolicy
  policy_kwargs:
    net_arch:
    - 64
    - 64
    activation_fn: tanh
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 5.0e-05
  clip_range: 0.2
  ent_coef: 0.0
  algo: ppo
  evaders:
  - worst_case
  - random_heading
seed: 21
command: uav-pursuit train --hyperparams training/configs/ppo_10uav_mixed.yaml --shield
  reciprocal --shield-opt margin=40 --shield-opt restart_gap=20 --bc-steps 5e5 --bc-epochs
  20 --bc-teacher shielded --total-timesteps 4e5 --checkpoint-freq 5e4 --seed 21 --threads
  1 --out /work/p10runs/bc10 --no-progress
versions:
  python: 3.11.7
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
safety:
  shield: reciprocal
  shield_options:
    margin: 40.0
    buffer: 0.5
    steps: 25
    tolerance: 0.002
    horizon: null
    rounds: 3
    restarts: 64
    restart_top: 4
    restart_gap: 20.0
    gap_tol: 0.01
  shield_penalty: 0.0
  lagrangian: null
bc:
  steps: 500000
  alpha: 0.0
  epochs: 20
  batch_size: 4096
  lr: 0.001
  teacher: shielded
