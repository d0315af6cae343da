python -m training.train --algo ppo --timesteps 3600000 --seed 0 --run-dir /work/scratch/s5/solo_busy --overwrite --no-progress-bar
