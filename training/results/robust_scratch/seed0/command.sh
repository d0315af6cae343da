python -m training.stages --plan training/plans/robust_from_scratch.yaml --seed 0 --run-dir runs/robust_scratch_s0 --resume
