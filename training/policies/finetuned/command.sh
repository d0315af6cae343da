# the run also had --run-dir <a scratch folder>, which changes nothing learned
python -m training.train --algo ppo --config training/configs/ppo_robust.yaml --init-from training/policies/symmetric/ppo_symmetric.zip --timesteps 8000000 --seed 0
