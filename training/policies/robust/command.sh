# One command from the 1.1 m/s walk of the records (training/plans/robust_walk.yaml; the run
# also had --run-dir <a scratch folder>, which changes nothing learned); ppo_robust.zip is
# its final model, the last stage's final model:
python -m training.stages --plan training/plans/robust_walk.yaml --seed 2 --run-dir runs/robust_s2
