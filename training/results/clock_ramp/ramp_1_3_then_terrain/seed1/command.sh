# the three stages of training/policies/terrain/command.sh from ramp_1_3/seedN/best_model.zip (each run also
# had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned)
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from ramp_1_3/seed1/best_model.zip --env-kwargs randomize=null --timesteps 6000000 --seed 1 --run-dir STAGE1
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE1/best_model.zip --env-kwargs 'randomize={motor_strength: [0.65, 1.0]}' --timesteps 4000000 --seed 1 --run-dir STAGE2
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE2/best_model.zip --timesteps 4000000 --seed 1
