"""The Gymnasium envs around the model: the single env (:mod:`.env`), the native vector env
(:mod:`.vector`), their shared per-step rules (:mod:`.rules`: health, reward, observation)
and their compiled step (:mod:`.compiled`), the varied worlds (:mod:`.terrain`,
:mod:`.worlds`, :mod:`.worldgen`), the left-right mirror maps (:mod:`.symmetry`), drawing
(:mod:`.rendering`) and the compile warm-up (:mod:`.warmup`).

May import: :mod:`biped_env.physics`, :mod:`biped_env.util`, gymnasium, numpy, numba (and
the render extra when drawing). Nothing of the tool, the controllers or training.
"""
