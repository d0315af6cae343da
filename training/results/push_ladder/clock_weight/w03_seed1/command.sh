# from the terrain walk shipped now (three stages), pushes of 0 to 8 N s either way every 1.5 to 3 s,
# the clock's contact weight 0.3, seed 1; the run also had --run-dir <a scratch folder> and --no-progress-bar
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/terrain/ppo_terrain.zip --env-kwargs 'pushes={interval: [1.5, 3.0], impulse: [0.0, 8.0], duration: 0.1, direction: both}' --set clock.weight=0.3 --timesteps 4000000 --seed 1
# then the push ladder of its best model
python -m baselines.evaluate --suite pushes --policy RUN/best_model.zip --out OUT
