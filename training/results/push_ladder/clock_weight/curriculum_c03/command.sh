# from w03's best model, pushes of 0 to 15 N s times each env's push level (training.curriculum.PushCurriculum,
# levels from 0.5, steps of 0.05), either way every 1.5 to 3 s, the clock's contact weight 0.3; the run also
# had --run-dir <a scratch folder> and --no-progress-bar
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/results/push_ladder/clock_weight/w03/best_model.zip --env-kwargs 'pushes={interval: [1.5, 3.0], impulse: [0.0, 15.0], duration: 0.1, direction: both}' --set clock.weight=0.3 'push_curriculum={step: 0.05, start: 0.5}' --timesteps 8000000 --seed 0
python -m baselines.evaluate --suite pushes --policy RUN/best_model.zip --out OUT    # ladder.md
