# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_clock.yaml --init-from ramp_1_3/seed1/best_model.zip --set reward_terms.energy=1.5 --timesteps 4000000 --seed 1
