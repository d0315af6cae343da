# Two stages from the symmetric walk (each run also had --run-dir <a scratch folder>, which changes
# nothing learned; the stage-1 run's files are in training/results/clock/stage1/).
# Stage 1 (then with --set hyperparams.learning_rate=3e-4, which configs/ppo_clock.yaml now holds):
python -m training.train --algo ppo --config training/configs/ppo_clock.yaml --init-from training/policies/symmetric/ppo_symmetric.zip --set reward_terms.energy=0.3 --timesteps 4000000 --seed 0 --run-dir STAGE1
# Stage 2 (then with --set reward_terms.energy=0.6 hyperparams.learning_rate=3e-4, as configs/ppo_clock.yaml holds):
python -m training.train --algo ppo --config training/configs/ppo_clock.yaml --init-from STAGE1/final_model.zip --timesteps 4000000 --seed 0
