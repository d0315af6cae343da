# a third stage from the shipped terrain walk, with a step of latency in half the episodes; the run also
# had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned; not shipped
python -m training.train --algo ppo --config training/configs/ppo_clock_terrain.yaml --init-from training/policies/terrain/ppo_terrain.zip --env-kwargs 'randomize={motor_strength: [0.65, 1.0], latency: [0, 1]}' --timesteps 4000000 --seed 0
