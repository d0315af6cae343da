python -m training.train --algo ppo --timesteps 12000000 --seed 0 --config /work/scratch/s3/cfg/flat.yaml --run-dir /work/scratch/s3/runs/m5 --set reward_terms.air_time=80
