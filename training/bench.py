"""End-to-end training speed: env steps per second of PPO and SAC, collection plus learning.

    python -m training.bench [--json out.json] [--ppo-updates 8] [--sac-steps 4000] [--rounds 3]

For each algorithm, in the same run and in turns (``--rounds``), two set-ups train from
scratch with SB3 exactly as ``python -m training.train`` builds them (the config's env
kwargs, target-speed reward, VecMonitor, VecNormalize, policy and hyperparameters; no
evaluation or checkpoints):

- ``dummy8``: the configs as shipped before the native adapter: PPO with DummyVecEnv of 8
  ``gym.make`` envs, n_steps 512, minibatch 256, 10 epochs; SAC's shipped hyperparameters
  with DummyVecEnv of 8;
- ``native``: the shipped config now (``training/configs/ppo.yaml``) through the native
  adapter (:mod:`training.native`); SAC's hyperparameters through the adapter with 8 envs.

Each is timed over a second ``learn`` call (the first loads the kernel and builds the
model), split into the time in ``collect_rollouts`` (envs + policy inference) and in
``train`` (the learner), and the set-ups' objects are out of the garbage collector's full
collections as in training (:mod:`training.heap`). The defaults time 8 PPO updates per
set-up in each of 3 rounds and report medians: a single round of 3 updates (half a second
of the native set-up on a quick host) moved the ratio between set-ups by a tenth from one
run to the next. Each round also times the bare native vector env (the native PPO
set-up's envs under uniform random actions, the training's env threads: ``vector_env`` in
the JSON), so that figures from hours in which a shared host runs at different speeds can
be told apart. The JSON is
``{"ppo": {"dummy8": S, "native": S, "learner_fraction": f, ...}, "sac": {...}}`` with S in
env steps/s and f the native set-up's share of wall time in the learner; the per-set-up
details (both fractions, steps, seconds) are beside them. Threads follow the training
script's rule (:mod:`training.threads`). No test asserts these figures: they depend on the
machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

from biped_env.util.atomic import atomic_write_text

def ppo_setup(n_envs: int, n_steps: int, batch_size: int, n_epochs: int) -> list[str]:
    """The config overrides of a PPO set-up through the native adapter."""
    return ["vec_env=native", f"n_envs={n_envs}", f"hyperparams.n_steps={n_steps}",
            f"hyperparams.batch_size={batch_size}", f"hyperparams.n_epochs={n_epochs}"]


#: PPO set-ups of the config table (training/README.md), over the current ppo.yaml:
#: envs x n_steps per update, minibatch, epochs; ``--candidates`` times them in one run.
CANDIDATES = {
    "A64_b256_e10": ppo_setup(64, 64, 256, 10),
    "E64_b1024_e10": ppo_setup(64, 64, 1024, 10),
    "B128_b1024_e5": ppo_setup(128, 64, 1024, 5),
    "C256_b4096_e4": ppo_setup(256, 64, 4096, 4),
    "D256_b8192_e4": ppo_setup(256, 64, 8192, 4),
    "F256_n32_b8192_e2": ppo_setup(256, 32, 8192, 2),
    "G256_n32_b4096_e1": ppo_setup(256, 32, 4096, 1),
    "H512_n16_b8192_e2": ppo_setup(512, 16, 8192, 2),
}
#: The PPO config shipped before the native adapter (set over the current ppo.yaml).
OLD_PPO = ["vec_env=dummy", "n_envs=8", "hyperparams.n_steps=512", "hyperparams.batch_size=256",
           "hyperparams.n_epochs=10", "mirror_coef=null", "reward_terms=null", "forward_speed_target=1.3",
           "hyperparams.learning_rate={schedule: linear, initial: 3.0e-4, final: 3.0e-5}"]


def setups(ppo_updates: int, sac_steps: int) -> dict[str, dict[str, dict[str, Any]]]:
    """algo -> set-up -> {overrides, timesteps}."""
    from . import train as T

    ppo = T.load_config("ppo")
    n_native = int(ppo["n_envs"]) * int(ppo["hyperparams"]["n_steps"])
    return {
        "ppo": {"dummy8": {"sets": OLD_PPO, "timesteps": 8 * 512 * ppo_updates},
                "native": {"sets": [], "timesteps": n_native * ppo_updates}},
        "sac": {"dummy8": {"sets": ["vec_env=dummy", "n_envs=8"], "timesteps": sac_steps},
                "native": {"sets": ["vec_env=native", "n_envs=8"], "timesteps": sac_steps}},
    }


def build(algo: str, sets: list[str], seed: int = 0, env_threads: int = 1):
    """(model, venv) as the training script builds them, without callbacks."""
    from . import train as T

    cfg = T.apply_overrides(T.load_config(algo), [], sets)
    cfg["env_kwargs"] = T.resolve_backend(cfg.get("env_kwargs") or {})
    hyper = T.build_hyperparams(algo, cfg.get("hyperparams"))
    if algo == "sac":
        hyper["learning_starts"] = 0  # time learning from the first step
    target = cfg.get("forward_speed_target")
    venv = T.make_vec_env(cfg["env_kwargs"], int(cfg["n_envs"]), int(cfg["max_episode_steps"]),
                          cfg.get("vec_env", "dummy"), forward_speed_target=None if target is None else float(target),
                          env_threads=env_threads)
    venv = T.wrap_envs(cfg, venv)
    policy, normalizer = T.policy_and_normalizer(cfg)
    norm = cfg.get("normalize")
    if norm is not None:
        venv = normalizer(venv, **{"gamma": hyper.get("gamma", 0.99), **norm})
    noise = T.build_action_noise(cfg.get("action_noise"), 4)
    if noise is not None:
        hyper["action_noise"] = noise
    model = T.model_class(algo, cfg, hyper)(policy, venv, seed=seed, device="cpu",
                               policy_kwargs=T.build_policy_kwargs(cfg.get("policy_kwargs")), verbose=0,
                               **hyper)
    T.apply_fast_tanh(model, cfg)
    T.apply_exploration(model, cfg, int(cfg["n_envs"]))
    return model, venv, cfg


def time_learn(model, timesteps: int) -> dict[str, float]:
    """Wall time of ``model.learn(timesteps)`` and its parts in collection and in the learner."""
    spent = {"collect": 0.0, "learn": 0.0}

    def timed(fn, key):
        def wrapper(*a, **kw):
            t = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                spent[key] += time.perf_counter() - t
        return wrapper

    from .heap import frozen_setup
    collect, train_ = model.collect_rollouts, model.train
    model.collect_rollouts, model.train = timed(collect, "collect"), timed(train_, "learn")
    try:
        with frozen_setup():   # as training.train learns
            before = model.num_timesteps
            t = time.perf_counter()
            model.learn(total_timesteps=timesteps, reset_num_timesteps=False, progress_bar=False)
            wall = time.perf_counter() - t
            steps = model.num_timesteps - before
    finally:  # the class's methods again (no instance attributes left behind)
        del model.collect_rollouts, model.train
    return {"steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
            "collect_fraction": spent["collect"] / wall, "learner_fraction": spent["learn"] / wall}


def vector_env_rate(env_kwargs: dict[str, Any], n_envs: int, env_threads: int = 1,
                    seconds: float = 1.0, seed: int = 0) -> float:
    """Env steps/s of the bare native vector env (``n_envs`` envs with ``env_kwargs``, the
    training's env threads) under uniform random actions for about ``seconds``: the host's
    speed in the same run, the ceiling of collection without SB3 and the learner."""
    import gymnasium as gym
    import numpy as np

    import biped_env

    env = gym.make_vec(biped_env.ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point",
                       num_threads=env_threads, **env_kwargs)
    try:
        env.reset(seed=seed)
        actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (64, n_envs, 4))
        env.step(actions[0])
        steps, t = 0, time.perf_counter()
        while True:
            env.step(actions[steps % 64])
            steps += 1
            elapsed = time.perf_counter() - t
            if elapsed >= seconds:
                return steps * n_envs / elapsed
    finally:
        env.close()


def run(ppo_updates: int = 8, sac_steps: int = 4000, rounds: int = 3, log=print,
        torch_threads: int | None = None, env_threads: int | None = None,
        algos: tuple[str, ...] = ("ppo", "sac")) -> dict[str, Any]:
    """The figures of the module docstring (medians over ``rounds``, taken in turns)."""
    import torch

    from .threads import apply_thread_plan
    torch_threads, env_threads = apply_thread_plan(torch_threads, env_threads)
    torch.set_num_threads(torch_threads)
    from biped_env.envs.warmup import warm_up
    warm_up("compiled", log=log)

    plan = {k: v for k, v in setups(ppo_updates, sac_steps).items() if k in algos}
    built = {}
    for algo, ways in plan.items():
        for way, spec in ways.items():
            model, venv, cfg = build(algo, spec["sets"], env_threads=env_threads)
            # first learn: kernel loaded, buffers and graphs made (one update / some steps)
            model.learn(total_timesteps=min(spec["timesteps"], 2 * int(cfg["n_envs"]) *
                                            int(cfg["hyperparams"].get("n_steps", 1))),
                        progress_bar=False)
            built[algo, way] = (model, venv, cfg)
    samples: dict[tuple[str, str], list[dict[str, float]]] = {k: [] for k in built}
    # the host's speed, in the same turns: the native PPO set-up's envs (or, with SAC alone,
    # SAC's) stepped bare
    host_cfg = built.get(("ppo", "native"), built[next(iter(built))])[2]
    host_kwargs, host_n = host_cfg["env_kwargs"], int(host_cfg["n_envs"])
    host: list[float] = []
    for _ in range(rounds):
        host.append(vector_env_rate(host_kwargs, host_n, env_threads))
        if log:
            log(f"bare vector env n_envs={host_n}: {host[-1]:,.0f} env steps/s (uniform random actions)")
        for (algo, way), (model, _, cfg) in built.items():
            r = time_learn(model, plan[algo][way]["timesteps"])
            samples[algo, way].append(r)
            if log:
                log(f"{algo} {way:6s} n_envs={cfg['n_envs']:3d}: {r['steps']} steps in {r['wall_s']:.1f} s = "
                    f"{r['steps_per_s']:,.0f} env steps/s (collection {r['collect_fraction']:.0%}, "
                    f"learner {r['learner_fraction']:.0%})")
    out: dict[str, Any] = {"torch_threads": torch_threads, "env_threads": env_threads, "rounds": rounds,
                           "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
                           "vector_env": {"n_envs": host_n, "steps_per_s": statistics.median(host),
                                          "rounds": host}}
    for algo in plan:
        res: dict[str, Any] = {}
        for way in plan[algo]:
            rs = samples[algo, way]
            res[way] = statistics.median(r["steps_per_s"] for r in rs)
            cfg = built[algo, way][2]
            res[f"{way}_detail"] = {
                "n_envs": int(cfg["n_envs"]), "vec_env": cfg["vec_env"],
                "steps": int(statistics.median(r["steps"] for r in rs)),
                "wall_s": statistics.median(r["wall_s"] for r in rs),
                "collect_fraction": statistics.median(r["collect_fraction"] for r in rs),
                "learner_fraction": statistics.median(r["learner_fraction"] for r in rs),
                **{k: v for k, v in (cfg.get("hyperparams") or {}).items()
                   if k in ("n_steps", "batch_size", "n_epochs", "train_freq", "gradient_steps")}}
        res["learner_fraction"] = res["native_detail"]["learner_fraction"]
        res["collect_fraction"] = res["native_detail"]["collect_fraction"]
        res["speedup"] = res["native"] / res["dummy8"]
        out[algo] = res
    for _, venv, _ in built.values():
        venv.close()
    return out


def candidate_speeds(updates: int = 2, rounds: int = 1, log=print) -> dict[str, dict[str, float]]:
    """End-to-end env steps/s (and the learner's share) of each of :data:`CANDIDATES` and of
    the old DummyVecEnv(8) set-up, ``updates`` PPO updates each, in turns, medians."""
    import torch

    from .threads import apply_thread_plan
    t_threads, _ = apply_thread_plan(None, None)
    torch.set_num_threads(t_threads)
    specs = {"dummy8": OLD_PPO, **CANDIDATES}
    built = {}
    for name, sets in specs.items():
        model, venv, cfg = build("ppo", sets)
        per_update = int(cfg["n_envs"]) * int(cfg["hyperparams"]["n_steps"])
        model.learn(total_timesteps=per_update, progress_bar=False)
        built[name] = (model, venv, per_update)
    samples: dict[str, list] = {k: [] for k in built}
    for _ in range(rounds):
        for name, (model, _, per_update) in built.items():
            r = time_learn(model, per_update * updates)
            samples[name].append(r)
            if log:
                log(f"{name:14s} {r['steps_per_s']:9,.0f} env steps/s (learner {r['learner_fraction']:.0%})")
    for _, venv, _ in built.values():
        venv.close()
    return {k: {"steps_per_s": statistics.median(r["steps_per_s"] for r in v),
                "learner_fraction": statistics.median(r["learner_fraction"] for r in v)} for k, v in samples.items()}


def markdown_table(res: dict[str, Any]) -> str:
    lines = ["| algorithm | set-up | envs | env steps/s | collection | learner | vs dummy8 |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for algo in [a for a in ("ppo", "sac") if a in res]:
        for way in ("dummy8", "native"):
            d = res[algo][f"{way}_detail"]
            ratio = res[algo][way] / res[algo]["dummy8"]
            lines.append(f"| {algo.upper()} | {way} ({d['vec_env']}) | {d['n_envs']} | {res[algo][way]:,.0f} | "
                         f"{d['collect_fraction']:.0%} | {d['learner_fraction']:.0%} | {ratio:.1f}x |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--json", default=None, help="write the figures here")
    p.add_argument("--ppo-updates", type=int, default=8, help="PPO updates timed per set-up")
    p.add_argument("--sac-steps", type=int, default=4000, help="SAC env steps timed per set-up")
    p.add_argument("--rounds", type=int, default=3, help="rounds, each set-up once per round (medians)")
    p.add_argument("--torch-threads", type=int, default=None, help="as training.train's (the thread rule)")
    p.add_argument("--env-threads", type=int, default=None, help="as training.train's (the thread rule)")
    p.add_argument("--algos", nargs="+", default=["ppo", "sac"], choices=["ppo", "sac"], help="which to time")
    p.add_argument("--candidates", action="store_true",
                   help="instead: time the PPO set-ups of the config table (bench.CANDIDATES)")
    a = p.parse_args(argv)
    if a.ppo_updates < 1 or a.sac_steps < 8 or a.rounds < 1:
        p.error("--ppo-updates and --rounds must be >= 1, --sac-steps >= 8")
    from .threads import apply_thread_plan
    try:  # before torch is imported (OpenMP reads its wait policy when it loads)
        apply_thread_plan(a.torch_threads, a.env_threads)
    except ValueError as exc:
        p.error(str(exc))
    from biped_env.util.extras import require
    for module in ("yaml", "torch", "stable_baselines3"):
        require(module, "training")
    if a.candidates:
        res = candidate_speeds(a.ppo_updates, a.rounds)
        if a.json:
            atomic_write_text(a.json, json.dumps(res, indent=2) + "\n")
        return 0
    res = run(a.ppo_updates, a.sac_steps, a.rounds, torch_threads=a.torch_threads, env_threads=a.env_threads,
              algos=tuple(a.algos))
    print(markdown_table(res))
    host = res["vector_env"]
    print(f"bare native vector env, {host['n_envs']} envs (the host's speed in this run): "
          f"{host['steps_per_s']:,.0f} env steps/s")
    if a.json:
        atomic_write_text(a.json, json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
