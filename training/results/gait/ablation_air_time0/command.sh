# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_gait.yaml --timesteps 10000000 --seed 0 --set reward_terms.air_time=0
