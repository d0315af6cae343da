# PPO on biped_env/FiveLinkBiped-v0. Every value is plain YAML; see training/train.py
# (CONFIG_KEYS) for what each key means and training/README.md for the reasoning.
algo: ppo
env_kwargs:
  backend: auto                 # 'compiled' when it exists, else 'reference' (slow)
  exclude_current_positions_from_observation: true   # a walking policy must not see x0
  forward_reward_weight: 3.0    # reward per (m/s) of torso speed, per 10 ms step
  healthy_reward: 1.0           # per healthy step
  ctrl_cost_weight: 5.0e-2      # per step, on sum(action**2) with actions in [-1, 1]
max_episode_steps: 1000         # 10 s training episodes
forward_speed_target: 1.3      # m/s: the forward reward peaks here (train.target_speed_reward; null: plain env reward)
n_envs: 64                      # chosen by the config table of training/README.md
vec_env: native                 # the compiled vector env through training.native (same transitions as dummy)
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, clip_reward: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -1.0
  ortho_init: true
hyperparams:
  n_steps: 64                   # x n_envs = 4096 steps per update, as before
  batch_size: 256               # larger minibatches ran faster but learned slower per
  n_epochs: 10                  #   wall second (training/README.md, the config table)
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: {schedule: linear, initial: 3.0e-4, final: 3.0e-5}
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
action_noise: null
eval: {freq: 100000, episodes: 10, max_episode_steps: 2000, deterministic: true}
checkpoint: {freq: 250000}
