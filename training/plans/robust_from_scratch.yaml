# The road to the push-robust walk from fresh networks, in one command:
#   python -m training.stages --plan training/plans/robust_from_scratch.yaml --seed 0 --run-dir runs/robust_scratch_s0
# (training/README.md, "policies/robust_scratch/"; its seed 0 is that policy). The records' road to
# plans/robust_walk.yaml's start, shortened to one stage each, then that plan's three stages, the
# first two with harder, closer phase pushes: the gait walk (configs/
# ppo_gait.yaml as it is), PPO with random pushes, the backward recoveries a search finds fitted
# into the walk, a faster walk, then pushes at the phase of the gait that fells it. Every stage
# trains over training/configs/ppo_gait.yaml with its own set and env_kwargs. From the fast stage
# on, each stage hands on the model that takes the two pushes best on held-out episodes among
# those that still walk (its start among them): a stage that trades the steps for a slide
# hands on the walk it started from.
algo: ppo
config: training/configs/ppo_gait.yaml
init_from: null
stages:
  - name: gait                     # the walk of policies/gait: configs/ppo_gait.yaml as it is
    timesteps: 10000000
    pick: best                     # the best evaluation from 7 M steps on (eval.best_from)
  - name: pushes                   # random pushes either way, the clock light: a walk that takes pushes
    timesteps: 8000000
    set: &pushes
      clock.ramp: null             # the clock and the energy term at their weights from the start
      reward_terms.energy_ramp: null
      eval.best_from: 0
      exploration: {std: 0.1, correlation: 0.95}   # a recovery is a run of like moments: correlated draws
      push_grace: 1.0              # the gait terms forgive the second after a push
      hyperparams.learning_rate: 3.0e-4
      clock.weight: 0.3            # a light clock: a recovery is a step out of turn
      push_curriculum: {step: 0.05, start: 0.5}    # each env's pushes from half the spec's, up by a walk of 6 m
    env_kwargs: &random_pushes
      pushes: {interval: [3.0, 5.0], impulse: [5.0, 18.0], duration: 0.1, direction: both}
  - name: recoveries               # the backward recoveries a search finds, fitted into the walk
    imitate:
      searches:
        - {scenario: push_back_15, seeds: 100-115, rounds: 5, envs: 128}
        - {scenario: push_back_15, seeds: 116-131, rounds: 5, envs: 128}
      own:                         # the walk's own steps through forward pushes, kept as they are
        - {scenario: push_fwd_15, seeds: 100-131, rounds: 1, envs: 8}
      own_weight: 10
      lr: 1.0e-4
  - name: fast                     # the same pushes, a faster walk: it took more of the backward pushes
    timesteps: 8000000
    # the pick of this stage and the next three: 20 held-out episodes of each 15 N s push (reset
    # seeds from 50000, apart from the suite's) and 2 episodes of 10 s on flat ground that must
    # meet every bound of a walk (baselines.metrics.WALK_BOUNDS); here the checkpoints after 5 M
    # steps and the final model
    pick:
      <<: &pick {validate: [push_back_15, push_fwd_15], episodes: 20, seed: 50000, walk: {episodes: 2, seconds: 10}}
      from_steps: 5000000
    set: {<<: *pushes, push_curriculum: {step: 0.05, start: 0.9}, forward_speed_target: 1.1}
    env_kwargs: *random_pushes
  - name: backward                 # backward pushes in the phase that fells the walk
    timesteps: 4000000
    pick: *pick
    set: &phase
      <<: *pushes
      push_curriculum: {step: 0.05, start: 0.9}
      forward_speed_target: 1.1
      # harder and closer together than robust_walk.yaml's 8 to 18 N s every 2 to 4 s: from this
      # start those took the suite's backward push in 25 to 85 % of the episodes (five seeds)
      phase_pushes: {impulse: [10.0, 20.0], direction: backward, gap: [1.5, 3.0]}
    env_kwargs: &sparse_pushes
      pushes: {interval: [4.0, 6.0], impulse: [5.0, 18.0], duration: 0.1, direction: both}
  - name: both                     # the same phase, either way
    timesteps: 3000000
    pick: *pick
    set: {<<: *phase, phase_pushes: {impulse: [10.0, 20.0], direction: both, gap: [1.5, 3.0]}}
    env_kwargs: *sparse_pushes
  - name: walk                     # the full clock and sparser pushes: a walk again, not a shuffle
    timesteps: 3000000
    pick: *pick
    set:
      <<: *phase
      hyperparams.learning_rate: 1.0e-4
      clock.weight: 1.0
      phase_pushes:
        - {impulse: [8.0, 18.0], direction: both, gap: [3.0, 5.0]}
        - {event: touchdown, impulse: [8.0, 18.0], direction: forward, gap: [3.0, 5.0]}
    env_kwargs:
      pushes: {interval: [5.0, 8.0], impulse: [5.0, 18.0], duration: 0.1, direction: both}
