python -m training.train --algo ppo --config training/configs/ppo_gait.yaml --timesteps 10000000 --seed 0 --run-dir runs/robust_scratch_s0/1_gait --no-progress-bar --overwrite
