# PPO on biped_env/FiveLinkBiped-v0: the symmetric, efficient walk of training/policies/symmetric.
# Every value is plain YAML; see training/config.py (CONFIG_KEYS) for what each key means and
# training/README.md for the measurements behind the choices.
algo: ppo
env_kwargs:
  backend: auto                 # 'compiled' when it exists, else 'reference' (slow)
  exclude_current_positions_from_observation: true   # a walking policy must not see x0
  forward_reward_weight: 3.0    # reward per (m/s) of torso speed, per 10 ms step
  healthy_reward: 1.0           # per healthy step
  ctrl_cost_weight: 5.0e-2      # per step, on sum(action**2) with actions in [-1, 1]
max_episode_steps: 1000         # 10 s training episodes
forward_speed_target: 0.8       # m/s: the forward reward peaks here (1.3 gave a fast limp)
n_envs: 256                     # the fast set-up G of the config table (training/README.md)
vec_env: native                 # the compiled vector env through training.native (same transitions as dummy)
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, clip_reward: 10.0}
policy: MlpPolicy
policy_kwargs:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -1.0
  ortho_init: true
hyperparams:
  n_steps: 32                   # x 256 envs = 8192 steps per update
  batch_size: 4096              # 2 minibatches x 2 epochs: the learner about a quarter of the time
  n_epochs: 2
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 1.0e-3         # constant: 3e-4 learned too little per sample at this batch
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
mirror_coef: 1.0                # the mirror loss (training.symmetry.MirrorPPO): a symmetric gait
reward_terms:                   # training.reward.GaitReward; the ablation in training/README.md
  energy: 0.05                  # mechanical power over body weight: a cost of transport below PD's
  action_rate: 0.2              # change of the action between steps: no bang-bang chatter
action_noise: null
eval: {freq: 500000, episodes: 10, max_episode_steps: 2000, deterministic: true}
checkpoint: {freq: 1000000}
