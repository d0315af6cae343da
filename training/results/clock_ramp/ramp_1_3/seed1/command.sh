# the run also had --run-dir <a scratch folder> and --no-progress-bar, which change nothing learned
python -m training.train --algo ppo --timesteps 8000000 --seed 1 --set 'clock={period: 1.0, weight: 1.0, band: 0.1, ramp: [1000000, 3000000]}'
