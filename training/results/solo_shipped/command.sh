python -m training.train --algo ppo --timesteps 3600000 --seed 0 --run-dir /work/scratch/s3/runs/solo --no-progress-bar
