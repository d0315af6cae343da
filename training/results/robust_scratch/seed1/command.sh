python -m training.stages --plan training/plans/robust_from_scratch.yaml --seed 1 --run-dir runs/robust_scratch_s1 --resume --verbose 0
# Stages 1 to 3 were trained by the plan before its fast and push stages picked a walking model (the same three stages, the same settings) and kept by --resume; stages 4 to 7 by this command.
