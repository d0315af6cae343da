# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_clock_scratch.yaml --timesteps 12000000 --seed 3 --set 'clock.ramp=[4000000, 6000000]' 'reward_terms.energy_ramp=[6000000, 10000000, 0.05]'
