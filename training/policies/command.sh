python -m training.train --algo ppo --timesteps 3000000 --seed 0 --run-dir runs/ppo_s0_t13 --no-progress-bar
