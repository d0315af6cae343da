# the run also had --run-dir <a scratch folder>, which changes nothing learned
python -m training.train --algo ppo --config training/configs/ppo_residual.yaml --timesteps 3000000 --seed 0
