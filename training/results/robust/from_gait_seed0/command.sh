# training/plans/robust_walk.yaml from policies/gait/ppo_gait.zip with a first stage 'fast' (plan.yaml here)
python -m training.stages --plan plan.yaml --seed 0 --run-dir runs/robust_from_gait_s0
