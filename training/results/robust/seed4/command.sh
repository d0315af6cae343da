python -m training.stages --plan training/plans/robust_walk.yaml --seed 4 --run-dir runs/robust_s4
