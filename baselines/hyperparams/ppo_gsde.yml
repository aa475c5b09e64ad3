# PPO with generalized state-dependent exploration (gSDE; Raffin, Kober, Stulp 2021,
# "Smooth exploration for robotic reinforcement learning", CoRL): the detour task,
# RL Zoo format (aiauv-train --hyperparams baselines/hyperparams/ppo_gsde.yml).
# Why (docs/results.md, section 5c): in front of the wall the end effector stalls at
# the dimple while the set-point sits on its leash ahead of it; only a push of the
# set-point sustained over tens of steps gets it out, which per-step Gaussian noise
# averages away and temporally correlated noise of the same size finds. gSDE's noise
# is a function of the policy's features, fixed between samples of its exploration
# matrix (sde_sample_freq -1: once per rollout of n_steps), so it pushes the same way
# in the same state. log_std_init -2.85 gives the same initial action noise (about
# 0.37 per entry) as ppo.yml's plain Gaussian (log_std_init -1.0). target_kl 0.03
# stops an update's epochs early: without it gSDE's updates measured approx_kl
# 0.3-0.65 and clip fractions 0.7-0.8 in the first 50k steps (0.1-0.2 with
# sde_sample_freq 16 or 32; ppo.yml's Gaussian: 0.01); its std follows the policy's
# features, which every update moves. Otherwise ppo.yml's entry.
aiauv_gym/AIAUVReachAround-v1:
  env_kwargs:
    action_mode: task_rates
    observation_blocks:
      [ee_position_error, ee_attitude_error, obstacle_relative_position,
       obstacle_safety_radius, setpoint_position_error, setpoint_attitude_error]
  env_wrapper:
    - aiauv_gym.wrappers.SafetyFilter:
        correction_penalty: 0.1
  n_envs: 4
  n_timesteps: !!float 1e6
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
  target_kl: 0.03
  use_sde: true
  sde_sample_freq: -1
  policy_kwargs: "dict(log_std_init=-2.85, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
