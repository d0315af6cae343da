python -m training.train --algo ppo --timesteps 6000000 --seed 2 --set policy=EquivariantMlpPolicy mirror_coef=null --run-dir /work/scratch/s9/scr/seed2 --no-progress-bar
