# Three stages from the clock walk, the policy equivariant by construction (each run also had
# --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned; stages 1 and 2
# were made as "--set policy=EquivariantMlpPolicy mirror_coef=null" over the config file of the
# time, the same resolved configs as configs/ppo_clock_terrain.yaml with the --env-kwargs below).
# Stage 1, no randomization (its files in training/results/equivariant/seed0/stage1/; best
# evaluation its last, 6.0 M steps):
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/clock/ppo_clock.zip --env-kwargs randomize=null --timesteps 6000000 --seed 0 --run-dir STAGE1
# Stage 2, motors of 65 to 100 % strength (training/results/equivariant/seed0/stage2/; best evaluation its last, 4.0 M steps):
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE1/best_model.zip --env-kwargs 'randomize={motor_strength: [0.65, 1.0]}' --timesteps 4000000 --seed 0 --run-dir STAGE2
# Stage 3, those motors and a step of latency in half the episodes (config.yaml here; the run was
# made with the same settings as --env-kwargs over the config file of the time); ppo_terrain.zip
# is its best evaluation:
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE2/best_model.zip --timesteps 4000000 --seed 0
