python -m training.train --algo ppo --timesteps 2000000 --seed 0 --run-dir /tmp/wt14_ship --overwrite --no-progress-bar
