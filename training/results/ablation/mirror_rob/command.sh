python -m training.train --algo ppo --timesteps 20000000 --seed 0 --config /work/scratch/s3/cfg/robust.yaml --run-dir /work/scratch/s3/runs/rob
