# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_clock_scratch.yaml --timesteps 10000000 --seed 1 --set policy=EquivariantMlpPolicy mirror_coef=null reward_terms.energy=1.2 reward_terms.posture=10.0 reward_terms.posture_target=0.2 reward_terms.air_time=10.0
