python -m training.train --algo ppo --timesteps 3600000 --seed 0 --run-dir <a scratch folder> --no-progress-bar
