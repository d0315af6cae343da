# PPO fine-tuning in varied worlds: training/configs/ppo.yaml with the terrain curriculum, domain
# randomization and pushes, started from the flat-ground walk (--init-from
# training/policies/symmetric/ppo_symmetric.zip); training/policies/finetuned was made with it
# (8 M steps): more of the robustness suite than the walk it started from, far from all of it.
# Every value is plain YAML; see training/config.py (CONFIG_KEYS) for what each key means and
# training/README.md for the measurements behind the choices.
algo: ppo
env_kwargs:
  backend: auto                 # 'compiled' when it exists, else 'reference' (slow)
  exclude_current_positions_from_observation: true   # a walking policy must not see x0
  # height_above_ground: true   # y0 - ground(x0) observed; the shipped run saw the world y0
                                # (training/results/height_above_ground: set it for a new run)
  forward_reward_weight: 3.0    # reward per (m/s) of torso speed, per 10 ms step
  healthy_reward: 1.0           # per healthy step
  ctrl_cost_weight: 5.0e-2      # per step, on sum(action**2) with actions in [-1, 1]
  terrain: {family: mixed, difficulty: 0.4}   # slopes, rough ground, steps: 0.4 in evaluation, the curriculum's in training
  randomize:                    # per episode (biped_env.envs.worlds)
    mass: [0.85, 1.15]          # each link's mass factor
    friction: [0.5, 1.0]        # on mus and muk
    motor_strength: [0.7, 1.0]  # per moment
    latency: [0, 1]             # steps
    obs_noise: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.0, 0.0]
  pushes: {interval: [3.0, 5.0], impulse: [0.0, 20.0], duration: 0.1, direction: both}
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
  learning_rate: 3.0e-4         # constant; lower than from scratch, not to lose the walk
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
mirror_coef: 1.0                # the mirror loss (training.symmetry.MirrorPPO): a symmetric gait
reward_terms:                   # training.reward.GaitReward; the ablation in training/README.md
  energy: 0.05                  # mechanical power over body weight: a cost of transport below PD's
  action_rate: 0.2              # change of the action between steps: no bang-bang chatter
curriculum: {up: 6.0, down: 2.0, step: 0.05, start: 0.0}   # per env, by the distance walked
action_noise: null
eval: {freq: 500000, episodes: 10, max_episode_steps: 2000, deterministic: true}
checkpoint: {freq: 1000000}
