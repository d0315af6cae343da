# PPO from scratch to a walk on mixed terrain, weak motors and latency below PD's cost of
# transport: the walk of training/policies/gait, in one command:
#   python -m training.train --algo ppo --config training/configs/ppo_gait.yaml --timesteps 10000000
# It is configs/ppo_clock_scratch.yaml (the clock ramped in from 1 M to 3 M env steps, the energy
# term from 3 M to 7 M) with the policy equivariant by construction, the energy term at 1.2, the
# torso asked to lean 0.2 rad forward (PD's lean; upright, the walks spent three times the hip
# power), the air-time term on top (no two steps in one half of the clock's stride), and the
# worlds of configs/ppo_clock_terrain.yaml from the first step: flat ground, slopes of up to 4
# degrees either way, rough ground of up to 2 cm and steps of up to 2 cm up or down, in segments
# of 2 to 5 m drawn afresh for every episode, observed with the torso's height above the ground;
# motors of 65 to 100 % strength and a step of latency in half the episodes
# (training/README.md, "policies/gait/").
# Every value is plain YAML; see training/config.py (CONFIG_KEYS) for what each key means and
# training/README.md for the measurements behind the choices.
algo: ppo
env_kwargs:
  backend: auto                 # 'compiled' when it exists, else 'reference' (slow)
  exclude_current_positions_from_observation: true   # a walking policy must not see x0
  height_above_ground: true     # observe y0 - ground(x0): a world height drifts out of range on slopes
  forward_reward_weight: 3.0    # reward per (m/s) of torso speed, per 10 ms step
  healthy_reward: 1.0           # per healthy step
  ctrl_cost_weight: 5.0e-2      # per step, on sum(action**2) with actions in [-1, 1]
  terrain: {family: mixed, degrees: [-4.0, 4.0], amplitude: [0.0, 0.02], height: [-0.02, 0.02], riser: [0.0, 0.0]}
  randomize: {motor_strength: [0.65, 1.0], latency: [0, 1]}
max_episode_steps: 1000         # 10 s training episodes
forward_speed_target: 0.8       # m/s: the forward reward peaks here (1.3 gave a fast limp)
n_envs: 256                     # the fast set-up G of the config table (training/README.md)
vec_env: native                 # the compiled vector env through training.native (same transitions as dummy)
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, clip_reward: 10.0}
policy: EquivariantMlpPolicy    # training.symmetry.EquivariantPolicy: with the mirror loss 2 of 5 seeds never stepped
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
mirror_coef: null               # none: the policy is equivariant by construction
reward_terms:                   # training.reward.GaitReward; the ablation in training/README.md
  energy: 1.2                   # at 0.6 three of four walks cost 0.64 to 0.84 (cost of transport)
  energy_ramp: [3000000, 7000000, 0.05]   # 0.05 while the walk is found, 1.2 from 7 M steps
  action_rate: 0.2              # change of the action between steps: no bang-bang chatter
  posture: 10.0                 # -10 (alpha - 0.2)^2 a step: PD's forward lean of the torso
  posture_target: 0.2           # rad, leaning forward; upright (0) the walks pressed the knees straight
  air_time: 10.0                # at each touchdown, 10 (min(air, 0.8 s) - 0.4 s): no double steps
action_noise: null
eval: {freq: 500000, episodes: 10, max_episode_steps: 2000, deterministic: true, best_from: 7000000}   # the best model once the energy ramp has ended
checkpoint: {freq: 1000000}
clock: {period: 1.0, weight: 1.0, band: 0.1, ramp: [1000000, 3000000]}   # a stride of 1 s (120 steps/min), its reward from 0 at 1 M steps to 1 at 3 M
