# FIRST_FIT_NOT_KEPT.zip: a first fit of imitated_r2/'s kind (the same command, from demonstrations made
# before d7922ca, whose corrections of the seeds the policy lives through alone were then taken out by
# hand); it took push_back_15 to 65 % and push_fwd_15 to 90 %. The fit was not kept.
# the run also had --run-dir <a scratch folder>, --overwrite and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_gait.yaml --init-from FIRST_FIT_NOT_KEPT.zip --timesteps 10000000 --seed 0 --set clock.ramp=null reward_terms.energy_ramp=null hyperparams.learning_rate=3e-4 clock.weight=0.3 eval.best_from=0 'exploration={std: 0.1, correlation: 0.95}' 'push_curriculum={step: 0.05, start: 0.9}' push_grace=1.0 --env-kwargs 'pushes={interval: [2.0, 4.0], impulse: [5.0, 18.0], duration: 0.1, direction: both}'
