# TD3 on biped_env/FiveLinkBiped-v0. Every value is plain YAML; see training/train.py
# (CONFIG_KEYS) for what each key means and training/README.md for the reasoning.
algo: td3
env_kwargs:
  backend: auto                 # 'compiled' when it exists, else 'reference' (slow)
  exclude_current_positions_from_observation: true   # a walking policy must not see x0
  forward_reward_weight: 3.0    # reward per (m/s) of torso speed, per 10 ms step
  healthy_reward: 1.0           # per healthy step
  ctrl_cost_weight: 5.0e-2      # per step, on sum(action**2) with actions in [-1, 1]
max_episode_steps: 1000         # 10 s training episodes
forward_speed_target: 1.3      # m/s: the forward reward peaks here (train.target_speed_reward; null: plain env reward)
n_envs: 1
vec_env: dummy
normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: [256, 256]
  activation_fn: relu
hyperparams:
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 8
  gradient_steps: 8
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
action_noise: {type: normal, sigma: 0.1}
eval: {freq: 20000, episodes: 5, max_episode_steps: 2000, deterministic: true}
checkpoint: {freq: 100000}
