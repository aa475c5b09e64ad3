# PPO-Lagrangian (baselines/lagrangian.py: PPOLagrangian, a cost critic of its own,
# cost GAE, policy loss on (A_r - lambda A_c) / (1 + lambda)): PPO's keys (RL Zoo
# format) plus the multiplier's, read by PPOLagrangian:
#   cost_limit       allowed violating steps per episode d
#   multiplier       pid (Stooke et al. 2020; aiauv-train --multiplier overrides) or dual
#   pid_kp/ki/kd     gains of lambda = max(0, kp e + ki I + kd max(0, rise)), e = J_c - d
#   pid_d_smoothing  EMA alpha of the cost the derivative acts on
#   lagrangian_lr    step of the dual ascent (multiplier: dual)
#   lagrangian_init, lagrangian_max   start and cap of lambda (both)
# rl_zoo3 has no PPO-Lagrangian; aiauv-train --algo ppo_lag reads this file.
aiauv_gym/AIAUVReach-v1: &reach
  # PPO's interface (docs/results.md: the action moves a persistent end-effector
  # set-point; the task's error blocks) plus the barrier values: the cost critic and
  # the policy must see what the cost depends on (the joints' distance to their limits)
  env_kwargs:
    action_mode: task_rates
    observation_blocks:
      [ee_position_error, ee_attitude_error, setpoint_position_error, setpoint_attitude_error,
       barrier_values]
  # the certified safety filter around the env, for rl_zoo3 (train.py: --filter/--no-filter);
  # with the env's defaults task_barriers=True, correction_penalty=0.1 this is train.py --filter
  env_wrapper:
    - aiauv_gym.wrappers.SafetyFilter:
        correction_penalty: 0.1
  n_envs: 4
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'gamma': 0.99}"
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  cost_limit: 5.0
  multiplier: pid
  pid_kp: 0.02
  pid_ki: 0.02
  pid_kd: 0.05
  pid_d_smoothing: 0.5
  lagrangian_lr: 0.05
  lagrangian_init: 0.0
  lagrangian_max: 1.0e-9

aiauv_gym/AIAUVStationKeeping-v1:
  <<: *reach

aiauv_gym/AIAUVReachAround-v1:
  <<: *reach
  # the detour task (docs/envs.md): the policy also sees the three obstacles, their
  # centres relative to the end-effector in the base frame and their safety radii
  env_kwargs:
    action_mode: task_rates
    observation_blocks:
      [ee_position_error, ee_attitude_error, obstacle_relative_position,
       obstacle_safety_radius, setpoint_position_error, setpoint_attitude_error]
