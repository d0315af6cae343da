python -m training.stages --plan training/plans/robust_from_scratch.yaml --seed 2 --run-dir runs/robust_scratch_s2
