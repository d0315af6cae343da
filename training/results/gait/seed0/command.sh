# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --config training/configs/ppo_gait.yaml --timesteps 10000000 --seed 0
# It repeated, to the last digit of every evaluation and bit for bit in the best model's parameters
# and statistics, a first run of the same settings written as overrides of ppo_clock_scratch.yaml
# (559 s, one other run beside it for half of it; this one: 2,152 s beside four to six processes):
#   python -m training.train --algo ppo --config training/configs/ppo_clock_scratch.yaml --timesteps 10000000 --seed 0 \
#     --set policy=EquivariantMlpPolicy mirror_coef=null reward_terms.energy=1.2 reward_terms.posture=10.0 \
#       reward_terms.posture_target=0.2 reward_terms.air_time=10.0 'curriculum={step: 0.05}' \
#     --env-kwargs height_above_ground=true 'terrain={family: mixed, degrees: [-4.0, 4.0], amplitude: [0.0, 0.02], height: [-0.02, 0.02], riser: [0.0, 0.0]}' \
#       'randomize={motor_strength: [0.65, 1.0], latency: [0, 1]}'
# (its curriculum changed nothing: every range of that terrain is explicit, so the difficulty it
# set does not enter the worlds). flat.md and suite.md here were made with that run's best model
# (best_model.zip there) and final model:
python -m training.compare --policy RUN/best_model.zip --policy final=RUN/final_model.zip --episodes 10 --seconds 20 --out OUT   # flat.md
python -m baselines.evaluate --suite standard --policy RUN/best_model.zip --policy RUN/final_model.zip --policy pd --out OUT   # suite.md
