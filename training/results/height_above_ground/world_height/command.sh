# the terrain policy shipped before the height above the ground: the config file has set
# height_above_ground: true since, so the same run today takes --env-kwargs height_above_ground=false
# the run was made as "--config training/configs/ppo_clock.yaml --env-kwargs 'terrain={family: mixed,
# degrees: [-4.0, 4.0], amplitude: [0.0, 0.02], height: [-0.02, 0.02], riser: [0.0, 0.0]}'" with
# --run-dir <a scratch folder>: the same resolved config as the file below (config.yaml), which
# changes nothing learned; ppo_terrain.zip is its best evaluation, at 4.5 M steps
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/clock/ppo_clock.zip --timesteps 6000000 --seed 0 --env-kwargs height_above_ground=false
