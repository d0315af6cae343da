python -m training.train --algo ppo --timesteps 4000000 --seed 0 --run-dir /work/scratch/s5/solo3 --overwrite --no-progress-bar
