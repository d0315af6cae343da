python -m training.stages --plan training/plans/robust_walk.yaml --seed 1 --run-dir runs/robust_s1
