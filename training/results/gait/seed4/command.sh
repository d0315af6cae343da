# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_gait.yaml --timesteps 10000000 --seed 4
# flat.md and suite.md: its best evaluation from 7 M steps on is its last (10.0 M), the final model:
python -m training.compare --policy late=RUN/final_model.zip --policy final=RUN/final_model.zip --episodes 10 --seconds 20 --out OUT   # flat.md
python -m baselines.evaluate --suite standard --policy RUN/final_model.zip --out OUT   # suite.md
