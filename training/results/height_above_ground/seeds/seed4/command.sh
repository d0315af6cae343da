# the terrain policy's two stages (training/policies/terrain/command.sh) with --seed 4, from the shipped
# clock walk; each run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/clock/ppo_clock.zip --env-kwargs randomize=null --timesteps 6000000 --seed 4 --run-dir STAGE1
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from STAGE1/best_model.zip --timesteps 4000000 --seed 4
