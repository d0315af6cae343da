python -m training.train --algo ppo --config training/configs/ppo_clock_robust.yaml --init-from training/policies/clock/ppo_clock.zip --timesteps 8000000 --seed 0 --run-dir <a scratch folder>
