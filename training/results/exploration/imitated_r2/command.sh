# The imitation repeated on the best PPO model after the first one, with the search's mean as the
# correction (--demo-correction mean; a seed that the policy lives through alone gives its own
# episode). The demonstrations are not kept; these commands write them again (the two backward
# searches side by side, each in its own process, about 4 minutes beside a training run).
python -m training.recovery --policy training/results/exploration/imitated_ppo_r2_2to4s/best_model.zip --scenario push_back_15 --seeds $(seq 300 315) --rounds 5 --envs 128 --demo-correction mean --demos back_300.npz
python -m training.recovery --policy training/results/exploration/imitated_ppo_r2_2to4s/best_model.zip --scenario push_back_15 --seeds $(seq 316 331) --rounds 5 --envs 128 --demo-correction mean --demos back_316.npz
python -m training.recovery --policy training/results/exploration/imitated_ppo_r2_2to4s/best_model.zip --scenario push_fwd_15 --seeds $(seq 300 331) --rounds 1 --envs 8 --demo-correction mean --demos fwd_own.npz
python -m training.imitate --model training/results/exploration/imitated_ppo_r2_2to4s/best_model.zip --demos back_300.npz back_316.npz --own fwd_own.npz --out training/results/exploration/imitated_r2 --own-weight 10 --lr 1e-4
# The third fit of training/README.md (35 % backward, 15 % forward; not kept): the same four commands
# with --policy / --model training/results/exploration/imitated_r2/best_model.zip and seeds 400 to 431
# (one forward seed found no survivor in its one round: 31 forward demonstrations).
