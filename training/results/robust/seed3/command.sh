python -m training.stages --plan training/plans/robust_walk.yaml --seed 3 --run-dir runs/robust_s3
