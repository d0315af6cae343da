python -m training.train --algo ppo --timesteps 6000000 --seed 3 --run-dir /work/scratch/s3/runs/sym_s3
