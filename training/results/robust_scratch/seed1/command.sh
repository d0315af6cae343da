python -m training.stages --plan training/plans/robust_from_scratch.yaml --seed 1 --run-dir runs/robust_scratch_s1
