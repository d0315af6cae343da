# The push-robust walk: three fine-tunings of a walk at 1.1 m/s, as one command
#   python -m training.stages --plan training/plans/robust_walk.yaml --seed 0 --run-dir runs/robust_s0
# (training/README.md, "policies/robust/"). Every stage trains over training/configs/ppo_gait.yaml
# with the plan's set and env_kwargs, then its own.
algo: ppo
config: training/configs/ppo_gait.yaml
# a walk at 1.1 m/s that takes 60 % of the suite's backward pushes of 15 N s (the records'
# fast_1.1/, itself fine-tuned from the fit of the recovery demonstrations)
init_from: training/policies/gait/ppo_gait.zip
set:
  clock.ramp: null                 # the clock and the energy term at their weights from the start
  reward_terms.energy_ramp: null
  eval.best_from: 0
  exploration: {std: 0.1, correlation: 0.95}   # a recovery is a run of like moments: correlated draws
  push_curriculum: {step: 0.05, start: 0.9}    # each env's pushes at 0.9 of the spec's, up by a walk of 6 m
  push_grace: 1.0                  # the gait terms forgive the second after a push
  forward_speed_target: 1.1        # m/s: the faster walk took more of the backward pushes
env_kwargs:
  pushes: {interval: [4.0, 6.0], impulse: [5.0, 18.0], duration: 0.1, direction: both}
stages:
  - name: fast
    timesteps: 8000000
    set:
      hyperparams.learning_rate: 3.0e-4
      clock.weight: 0.3
    env_kwargs:
      pushes: {interval: [3.0, 5.0], impulse: [5.0, 18.0], duration: 0.1, direction: both}
  - name: backward                 # backward pushes in the phase that fells the walk
    timesteps: 4000000
    set:
      hyperparams.learning_rate: 3.0e-4
      clock.weight: 0.3            # a light clock: a recovery is a step out of turn
      phase_pushes: {impulse: [8.0, 18.0], direction: backward, gap: [2.0, 4.0]}
  - name: both                     # the same phase, either way
    timesteps: 3000000
    set:
      hyperparams.learning_rate: 3.0e-4
      clock.weight: 0.3
      phase_pushes: {impulse: [8.0, 18.0], direction: both, gap: [2.0, 4.0]}
  - name: walk                     # the full clock and sparser pushes: a walk again, not a shuffle
    timesteps: 3000000
    set:
      hyperparams.learning_rate: 1.0e-4
      clock.weight: 1.0
      phase_pushes:
        - {impulse: [8.0, 18.0], direction: both, gap: [3.0, 5.0]}
        - {event: touchdown, impulse: [8.0, 18.0], direction: forward, gap: [3.0, 5.0]}
    env_kwargs:
      pushes: {interval: [5.0, 8.0], impulse: [5.0, 18.0], duration: 0.1, direction: both}
