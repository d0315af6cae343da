# training/plans/robust_walk.yaml with pick: {validate: [...], episodes: 20, seed: 50000} on each stage (plan.yaml here)
python -m training.stages --plan plan.yaml --seed 0 --run-dir runs/robust_validated_s0
