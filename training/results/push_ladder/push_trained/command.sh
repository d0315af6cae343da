# made before the terrain walk became equivariant and took a third stage: configs/ppo_clock_terrain.yaml and
# policies/terrain/ppo_terrain.zip were then the mirror-loss policy's (MlpPolicy; config.yaml here holds the settings of the run)
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/terrain/ppo_terrain.zip --env-kwargs 'pushes={interval: [1.5, 3.0], impulse: [0.0, 6.0], duration: 0.1, direction: both}' --timesteps 6000000 --seed 0 --run-dir RUN
