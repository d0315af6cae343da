python -m training.train --algo ppo --timesteps 3600000 --seed 0 --run-dir runs/solo_shipped_5
