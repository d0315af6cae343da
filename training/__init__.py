"""Training with stable-baselines3 (:mod:`training.train`) and the comparison of learned gaits
with the reference policies (:mod:`training.compare`). See training/README.md.

``training.load_policy(path)`` loads a trained model with its config and VecNormalize
statistics into an object with SB3's ``predict``; ``training.make_vec_env(n_envs, seed, **env_kwargs)``
makes SB3's VecEnv over the native vector env (:mod:`training.native`); torch and SB3 are
imported on first use.
"""

_LAZY = {"load_policy": "loading", "LearnedPolicy": "loading", "make_vec_env": "native",
         "NativeVecEnv": "native"}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
