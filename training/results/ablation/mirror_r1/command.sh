python -m training.train --algo ppo --timesteps 12000000 --seed 0 --config /work/scratch/s3/cfg/residual.yaml --run-dir /work/scratch/s3/runs/r1
