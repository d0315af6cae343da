python -m training.stages --plan training/plans/robust_from_scratch.yaml --seed 2 --run-dir runs/robust_scratch_s2 --resume --verbose 0
# Stages 1 to 4 are those of the plan's earlier forms (the same four stages, the same settings), kept by --resume; stages 5 to 7 were trained by this command with the plan as it is (harder, closer phase pushes in the backward and both stages).
