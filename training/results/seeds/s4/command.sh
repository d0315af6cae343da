python -m training.train --algo ppo --timesteps 6000000 --seed 4 --run-dir /work/scratch/s3/runs/sym_s4
