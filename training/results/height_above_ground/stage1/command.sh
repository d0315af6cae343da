# Stage 1 of training/policies/terrain (see its command.sh): made as "--set hyperparams.learning_rate=1.0e-4"
# over the config file of the time, which had no randomize, with --run-dir <a scratch folder>: the same
# resolved config as the file below (config.yaml), which changes nothing learned; ppo_terrain_stage1.zip
# is its best evaluation, its last (6.0 M steps)
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/clock/ppo_clock.zip --env-kwargs randomize=null --timesteps 6000000 --seed 0
