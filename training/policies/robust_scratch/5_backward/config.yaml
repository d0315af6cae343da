algo: ppo
env_kwargs:
  backend: compiled
  exclude_current_positions_from_observation: true
  height_above_ground: true
  forward_reward_weight: 3.0
  healthy_reward: 1.0
  ctrl_cost_weight: 0.05
  terrain:
    family: mixed
    degrees:
    - -4.0
    - 4.0
    amplitude:
    - 0.0
    - 0.02
    height:
    - -0.02
    - 0.02
    riser:
    - 0.0
    - 0.0
  randomize:
    motor_strength:
    - 0.65
    - 1.0
    latency:
    - 0
    - 1
  pushes:
    interval:
    - 4.0
    - 6.0
    impulse:
    - 5.0
    - 18.0
    duration: 0.1
    direction: both
max_episode_steps: 1000
forward_speed_target: 1.1
n_envs: 256
vec_env: native
normalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
  clip_reward: 10.0
policy: EquivariantMlpPolicy
policy_kwargs:
  net_arch:
    pi:
    - 64
    - 64
    vf:
    - 64
    - 64
  activation_fn: tanh
  log_std_init: -1.0
  ortho_init: true
hyperparams:
  n_steps: 32
  batch_size: 4096
  n_epochs: 2
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
mirror_coef: null
reward_terms:
  energy: 1.2
  energy_ramp: null
  action_rate: 0.2
  posture: 10.0
  posture_target: 0.2
  air_time: 10.0
action_noise: null
eval:
  freq: 500000
  episodes: 10
  max_episode_steps: 2000
  deterministic: true
  n_envs: 10
  best_from: 0
checkpoint:
  freq: 1000000
clock:
  period: 1.0
  weight: 0.3
  band: 0.1
  ramp: null
exploration:
  std: 0.1
  correlation: 0.95
push_grace: 1.0
push_curriculum:
  step: 0.05
  start: 0.9
phase_pushes:
  impulse:
  - 10.0
  - 20.0
  direction: backward
  gap:
  - 1.5
  - 3.0
