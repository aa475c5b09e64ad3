# PPO on the AIAUV envs, RL Zoo format: rl_zoo3 reads this file as it is
#   python -m rl_zoo3.train --algo ppo --env aiauv_gym/AIAUVReach-v1 \
#       --gym-packages aiauv_gym --conf-file baselines/hyperparams/ppo.yml
# (installed package: --conf-file baselines.hyperparams.ppo), and so does aiauv-train.
# In the task modes the CLF-ECBF QP that tracks the agent's set-points holds the
# barriers (env kwarg task_barriers, default True) and env_wrapper adds the certified
# SafetyFilter; aiauv-train --no-filter removes both (the measurements: docs/results.md).
aiauv_gym/AIAUVReach-v1: &reach
  # the interface PPO learns with (docs/results.md): the action moves a persistent
  # end-effector set-point; the observation keeps the task's error blocks only
  env_kwargs:
    action_mode: task_rates
    observation_blocks:
      [ee_position_error, ee_attitude_error, setpoint_position_error, setpoint_attitude_error, barrier_values]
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
