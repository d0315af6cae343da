# the shipped symmetric command (configs/ppo.yaml) from scratch with the policy equivariant; the run
# also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --timesteps 6000000 --seed 2 --set policy=EquivariantMlpPolicy mirror_coef=null
