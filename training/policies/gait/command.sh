# One command from scratch (the run also had --run-dir <a scratch folder> and --no-progress-bar,
# which change nothing learned); ppo_gait.zip is its best_model.zip (the best evaluation from
# 7 M steps on, eval.best_from), at 9.0 M steps:
python -m training.train --algo ppo --config training/configs/ppo_gait.yaml --timesteps 10000000 --seed 0
