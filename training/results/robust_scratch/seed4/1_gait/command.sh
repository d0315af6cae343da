python -m training.train --algo ppo --timesteps 10000000 --seed 4 --config training/configs/ppo_gait.yaml --run-dir runs/robust_scratch_s4/1_gait
