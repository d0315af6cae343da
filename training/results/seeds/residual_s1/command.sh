python -m training.train --algo ppo --config training/configs/ppo_residual.yaml --timesteps 3000000 --seed 1 --run-dir /work/scratch/s3/runs/res_s1 --no-progress-bar
