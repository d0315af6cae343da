# the terrain policy's three stages (training/policies/terrain/command.sh) with --seed 4, from the shipped
# clock walk, the policy equivariant (stages 1 and 2 made as "--set policy=EquivariantMlpPolicy
# mirror_coef=null" over the config file of the time, stage 3 with the stage's randomization as
# --env-kwargs over it: the same resolved configs as these lines give with configs/ppo_clock_terrain.yaml
# now); each run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/clock/ppo_clock.zip --env-kwargs randomize=null --timesteps 6000000 --seed 4 --run-dir STAGE1
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE1/best_model.zip --env-kwargs 'randomize={motor_strength: [0.65, 1.0]}' --timesteps 4000000 --seed 4 --run-dir STAGE2
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE2/best_model.zip --timesteps 4000000 --seed 4
