python -m training.stages --plan training/plans/robust_from_scratch.yaml --seed 0 --run-dir runs/robust_scratch_s0 --verbose 0
# ppo_robust_scratch.zip is this command's final model: seed 0's backward stage's final model, which the both and walk stages' picks handed on. The command ran alone from fresh networks in 1,609 s (26.8 min; its stages 1,605 s) on the 2-core VM.
