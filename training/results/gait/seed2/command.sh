# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_gait.yaml --timesteps 10000000 --seed 2
# flat.md and suite.md (seeds 1 and 2 together): each seed's best evaluation from 7 M steps on (eval.best_from of configs/ppo_gait.yaml; the run was made before the key, so its best_model.zip is its best evaluation overall, seed 1 at 6.0 M, seed 2 at 4.0 M), its checkpoint at 10.0 M (seed 1) and 9.0 M (seed 2):
python -m training.compare --policy s1_10M=RUN1/checkpoints/model_9999360_steps.zip --policy s2_9M=RUN2/checkpoints/model_8999424_steps.zip --episodes 10 --seconds 20 --out OUT   # flat.md
python -m baselines.evaluate --suite standard --policy RUN1/checkpoints/model_9999360_steps.zip --policy RUN2/checkpoints/model_8999424_steps.zip --out OUT   # suite.md
