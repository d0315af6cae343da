python -m training.stages --plan training/plans/robust_walk.yaml --seed 2 --run-dir runs/robust_s2
