# Two stages from the clock walk, the policy equivariant by construction (each run also had
# --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned; both were made
# as "--set policy=EquivariantMlpPolicy mirror_coef=null" over the config file of the time, the same
# resolved config as configs/ppo_clock_terrain.yaml now). Stage 1 (its files in
# training/results/equivariant/seed0/stage1/; best evaluation its last, 6.0 M steps):
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/clock/ppo_clock.zip --env-kwargs randomize=null --timesteps 6000000 --seed 0 --run-dir STAGE1
# Stage 2, motors of 65 to 100 % strength (config.yaml here); ppo_terrain.zip is its best evaluation, its last (4.0 M steps):
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE1/best_model.zip --timesteps 4000000 --seed 0
