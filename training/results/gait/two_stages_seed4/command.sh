# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
# RUN4: the run of training/results/clock_ramp/energy12_lean10_air10/seed4/command.sh (seed 4, flat ground)
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from RUN4/final_model.zip --timesteps 6000000 --seed 0 --set reward_terms.energy=1.2 reward_terms.posture=10.0 reward_terms.posture_target=0.2 reward_terms.air_time=10.0
