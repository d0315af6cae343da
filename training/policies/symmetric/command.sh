# the run also had --run-dir <a scratch folder>, which changes nothing learned
python -m training.train --algo ppo --timesteps 6000000 --seed 0
