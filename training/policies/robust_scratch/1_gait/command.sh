python -m training.train --algo ppo --timesteps 10000000 --seed 0 --config training/configs/ppo_gait.yaml --run-dir runs/robust_scratch_s0/1_gait
