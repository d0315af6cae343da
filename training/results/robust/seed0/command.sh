python -m training.stages --plan training/plans/robust_walk.yaml --seed 0 --run-dir runs/robust_s0
