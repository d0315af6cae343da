python -m training.train --algo ppo --timesteps 6000000 --seed 1 --set policy=EquivariantMlpPolicy mirror_coef=null --run-dir /work/scratch/s9/scr/seed1 --no-progress-bar
