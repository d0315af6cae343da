python -m training.train --algo ppo --timesteps 6000000 --seed 2 --run-dir /work/scratch/s3/runs/sym_s2
