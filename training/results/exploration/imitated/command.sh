# The demonstrations (not kept: 2 to 4 MB each; these commands write them again, about 3 minutes
# each on a core of its own), then the imitation. The two backward searches ran side by side, each
# in its own process (the search's generator starts at 0 in each, so the split matters).
python -m training.recovery --policy training/results/exploration/gait_slow_pushes_r2/best_model.zip --scenario push_back_15 --seeds $(seq 100 115) --rounds 5 --envs 128 --demos back_100.npz
python -m training.recovery --policy training/results/exploration/gait_slow_pushes_r2/best_model.zip --scenario push_back_15 --seeds $(seq 116 131) --rounds 5 --envs 128 --demos back_116.npz
# the forward pushes, as the policy's own steps: round 1's first draw is no correction, which lives
python -m training.recovery --policy training/results/exploration/gait_slow_pushes_r2/best_model.zip --scenario push_fwd_15 --seeds $(seq 100 131) --rounds 1 --envs 8 --demos fwd_own.npz
python -m training.imitate --model training/results/exploration/gait_slow_pushes_r2/best_model.zip --demos back_100.npz back_116.npz --own fwd_own.npz --out training/results/exploration/imitated --own-weight 10 --lr 1e-4
# The other fits of the table in training/README.md ("Teaching the recoveries"), each from the same start:
#   --demos back_100.npz back_116.npz --own-weight 1 --lr 3e-4            (the walk falls)
#   --demos back_100.npz back_116.npz --own-weight 10 --lr 1e-4
#   --demos back_100.npz back_116.npz --own-weight 100 --lr 1e-4
# and the second fit, from this model, with its own backward demonstrations added:
#   python -m training.recovery --policy training/results/exploration/imitated/best_model.zip --scenario push_back_15 --seeds $(seq 200 223) --rounds 5 --envs 128 --demos back_200.npz
#   python -m training.imitate --model training/results/exploration/imitated/best_model.zip --demos back_100.npz back_116.npz back_200.npz --own fwd_own.npz --out <folder> --own-weight 10 --lr 1e-4
