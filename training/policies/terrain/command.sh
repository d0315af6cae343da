# Two stages from the clock walk (each run also had --run-dir <a scratch folder>, which changes
# nothing learned). Stage 1, made as "--set hyperparams.learning_rate=1.0e-4" over the config file
# of the time, which had no randomize (the same resolved config); its files, with its best
# evaluation (its last, 6.0 M steps), are in training/results/height_above_ground/stage1/:
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/clock/ppo_clock.zip --env-kwargs randomize=null --timesteps 6000000 --seed 0 --run-dir STAGE1
# Stage 2, made as "--env-kwargs 'randomize={motor_strength: [0.65, 1.0]}'" over the same
# (the same resolved config as config.yaml here); ppo_terrain.zip is its best evaluation, its last (4.0 M steps):
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE1/best_model.zip --timesteps 4000000 --seed 0
