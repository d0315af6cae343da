python -m training.train --algo ppo --timesteps 10000000 --seed 3 --config training/configs/ppo_gait.yaml --run-dir runs/robust_scratch_s3/1_gait
