# PPO fine-tuning of the clock walk (training/policies/clock) on mixed terrain: this is
# configs/ppo_clock.yaml with a terrain of flat ground, slopes of up to 4 degrees either way, rough
# ground of up to 2 cm and steps of up to 2 cm up or down, in segments of 2 to 5 m (no stairs),
# drawn afresh for every episode, observed with the torso's height above the ground, motors of
# 65 to 100 % strength and a step of latency in half the episodes; no other randomization, no
# pushes, no curriculum; the policy equivariant by construction (the clock walk's MlpPolicy
# symmetrized). The walk of training/policies/terrain, in three stages (terrain/command.sh):
#   1. --init-from training/policies/clock/ppo_clock.zip --env-kwargs randomize=null --timesteps 6000000 --seed 0
#   2. --init-from STAGE1/best_model.zip --env-kwargs 'randomize={motor_strength: [0.65, 1.0]}' --timesteps 4000000 --seed 0
#   3. --init-from STAGE2/best_model.zip --timesteps 4000000 --seed 0   (this file as it is)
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
  randomize: {motor_strength: [0.65, 1.0], latency: [0, 1]}   # stage 3; stage 2: weak motors only; stage 1: none
max_episode_steps: 1000         # 10 s training episodes
forward_speed_target: 0.8       # m/s: the forward reward peaks here (1.3 gave a fast limp)
n_envs: 256                     # the fast set-up G of the config table (training/README.md)
vec_env: native                 # the compiled vector env through training.native (same transitions as dummy)
normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, clip_reward: 10.0}
policy: EquivariantMlpPolicy    # training.symmetry.EquivariantPolicy: a symmetric walk in 5 of 5 seeds (3 with the mirror loss)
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
  learning_rate: 1.0e-4         # 3e-4 climbed as well but broke the clock's rhythm on flat ground
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
mirror_coef: null               # none: the policy is equivariant by construction
reward_terms:                   # training.reward.GaitReward; the ablation in training/README.md
  energy: 0.6                   # stage 1: 0.3 (the clock's long steps cost 0.8 at 0.05 to 0.3)
  action_rate: 0.2              # change of the action between steps: no bang-bang chatter
action_noise: null
eval: {freq: 500000, episodes: 10, max_episode_steps: 2000, deterministic: true}
checkpoint: {freq: 1000000}
clock: {period: 1.0, weight: 1.0, band: 0.1}   # a stride of 1 s (120 steps/min); the mirror is half a stride on
