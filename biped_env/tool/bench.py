"""Benchmark: speed of the env beside MuJoCo's Walker2d-v5, accuracy, start-up time.

``python -m biped_env.tool.bench`` prints a table and writes the figures as JSON (``--json``).
Rates are medians over ``--repeats`` rounds, in env steps per second (one step = ``st``);
every run is measured once per round, in turns (:func:`round_robin`), and each ratio to
Walker2d-v5 is the median of the ratios within a round. Random actions uniform in the
action box, episodes reset when they end.

- single env through ``gym.make`` (the default, compiled backend), and the layers below it:
  the bare env (``.unwrapped``), ``Simulator.step`` and the raw kernel call (also in three
  regimes, :func:`kernel_regimes`);
- the native vector env through ``gym.make_vec`` for each ``--sizes`` N (env steps/s, N per
  vector step);
- Walker2d-v5 through ``gym.make`` when mujoco is installed (the ``bench`` extra), and the
  ratios to it;
- accuracy at the chosen ``sim_dt``: free-flight energy drift over 1 s, the drop test's
  error against statics and its largest angle difference over 3 s from the same test at
  ``sim_dt = 1e-5`` (issue 2's criteria: 1e-6, 0.1 %, 1e-3 rad), diverged steps among
  ``--stability-steps`` of random and of bang-bang actions (none), and the compiled step
  against the reference one (1 s from the report's initial state);
- accuracy under exploration: from each state of ``--exploration-steps`` steps of uniform
  random and of bang-bang actions, the energy after the default step against that after
  the same step at ``sim_dt = 1e-4`` (share of steps off by more than 1 J, the worst step;
  :func:`exploration_accuracy`);
- varied worlds (:data:`WORLDS`): the vector env at ``--worlds-size`` N with the mixed
  terrain at difficulty 1, every randomization and pushes on, beside the plain vector env
  of that N in the same rounds (the ratio of their rates, per round), and the time of a
  single-env reset that builds a new terrain;
- start-up: a fresh process to its first env step, with an empty numba cache (cold: the
  first-ever compile) and again with that cache (warm).

No test asserts any of these figures; they depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np

ENV_ID = "biped_env/FiveLinkBiped-v0"
WALKER_ID = "Walker2d-v5"


def _rate_once(run: Callable[[], int]) -> tuple[float, float]:
    """(steps done by ``run()``) per second of wall time and per second of this process's
    CPU time (all its threads)."""
    t, c = time.perf_counter(), time.process_time()
    n = run()
    return n / (time.perf_counter() - t), n / max(time.process_time() - c, 1e-9)


def round_robin(runs: dict[str, Callable[[], int]], repeats: int) -> dict[str, list]:
    """Each of ``runs`` once per round, ``repeats`` rounds: name -> [(wall, cpu) per round].

    On a machine whose load drifts (other jobs, other tenants of the host) measurements made
    minutes apart differ by tens of percent; taken in turns, every run sees the same spread
    of conditions, and a ratio taken within a round compares like with like. The CPU rate
    of a one-thread loop hardly depends on the share of a core it gets."""
    out: dict[str, list] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            out[name].append(_rate_once(run))
    return out


def _medians(rounds: list) -> dict[str, float]:
    return {"wall": float(statistics.median(r[0] for r in rounds)),
            "cpu": float(statistics.median(r[1] for r in rounds))}


def _env_loop(env, steps: int, seed: int) -> Callable[[], int]:
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, (steps,) + low.shape).astype(env.action_space.dtype)
    env.reset(seed=seed)

    def run() -> int:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return steps
    return run


def single_env_runs(steps: int, sim_dt: float | None, seed: int = 0) -> tuple[dict, list]:
    """Runs (see :func:`round_robin`) of one env through gym.make, bare, of Simulator.step
    and of the kernel (also in the regimes of :func:`kernel_regimes`); and the envs to close."""
    import gymnasium as gym

    from biped_env.physics.compiled import kernel as _kernel
    from biped_env.physics.simulator import SimState

    kwargs = {} if sim_dt is None else {"sim_dt": sim_dt}
    env = gym.make(ENV_ID, **kwargs)
    bare = gym.make(ENV_ID, **kwargs).unwrapped
    runs = {"gym_make": _env_loop(env, steps, seed), "unwrapped": _env_loop(bare, steps, seed)}

    sim, params = bare._sim, bare.params
    init = params.initstate
    rng = np.random.default_rng(seed)
    moments = rng.uniform(-1, 1, (steps, 4)) * bare.max_torque
    start = SimState(init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy())

    def run_sim() -> int:
        s = start
        for k, m in enumerate(moments):
            if k % 100 == 0:   # restart every second, before a fall
                s = start
            s = sim.step(s, m)
        return steps
    runs["simulator_step"] = run_sim

    p, cfg, ground = sim.kernel_args
    x0 = np.concatenate([init.coordinates, init.speeds, init.gcstate])

    def run_kernel() -> int:
        x = x0.copy()
        for k in range(steps):
            if k % 100 == 0:
                x[:] = x0
            _kernel.step(x, moments[k], p, cfg, ground)
        return steps
    runs["kernel_step"] = run_kernel

    # the kernel in three regimes, the same work in every repeat
    for name, (xs, ms, args) in kernel_regimes(sim_dt, seed).items():
        def run_regime(xs=xs, ms=ms, args=args) -> int:
            for x, m in zip(xs, ms):
                _kernel.step(x.copy(), m, *args)
            return len(xs)
        runs[f"kernel_{name}"] = run_regime
    return runs, [env, bare]


def kernel_regimes(sim_dt: float | None, seed: int = 0, n: int = 1000) -> dict:
    """States and moments (N m) of three regimes, ``n`` each, with the kernel's arguments:

    - ``random``: episodes of the default env under random actions (uniform moments of
      +-50 N m, reset noise, restarted every 60 steps): falls, flight, knee stops, slips;
    - ``standing``: double support, knees bent 0.1 rad against the limiter, hip PD (ROS2
      substeps, no branch switching);
    - ``flight``: high above the ground, knees free (RK3 substeps).
    """
    from biped_env.physics.compiled import kernel as _kernel
    from biped_env.physics.compiled import layout
    from biped_env.physics import scenarios
    from biped_env.envs.env import DEFAULT_MAX_TORQUE
    from biped_env.physics.params import make_params

    def kargs(prm):
        return np.array(prm.constants()), layout.make_cfg(prm), layout.make_ground(prm)

    def state(prm):
        i = prm.initstate
        return np.concatenate([i.coordinates, i.speeds, i.gcstate])

    out = {}
    rng = np.random.default_rng(seed)
    prm = make_params(sim_dt=sim_dt)
    args = kargs(prm)
    x0 = state(prm)
    xs, ms = [], []
    for k in range(n):
        if k % 60 == 0:
            x = x0 + np.concatenate([rng.uniform(-5e-3, 5e-3, 14), np.zeros(4)])
        m = rng.uniform(-DEFAULT_MAX_TORQUE, DEFAULT_MAX_TORQUE, 4)
        xs.append(x.copy())
        ms.append(m)
        _kernel.step(x, m, *args)
    out["random"] = (xs, ms, args)

    drop = scenarios.drop_params(sim_dt)
    q = drop.initstate.coordinates.copy()
    q[5:7] = 0.1
    prm = make_params(knees=dict(min=0.0, max=0.1), sim_dt=sim_dt,
                      initstate=dict(coordinates=q, speeds=np.zeros(7)))
    args = kargs(prm)
    x = state(prm)
    for _ in range(200):   # settle: 2 s
        m = np.array([-60.0 * (x[3] - q[3]) - 2.0 * x[10], -60.0 * (x[4] - q[4]) - 2.0 * x[11],
                      0.0, 0.0])
        _kernel.step(x, m, *args)
    out["standing"] = ([x.copy()] * n, [m] * n, args)

    prm = scenarios.flight_params(sim_dt)
    out["flight"] = ([state(prm)] * n, [np.zeros(4)] * n, kargs(prm))
    return out


def vector_env_runs(sizes: list[int], env_steps: int, sim_dt: float | None, seed: int = 0,
                    num_threads: int | None = None) -> tuple[dict, list]:
    """Runs (env steps) of the native vector env for each N (``num_threads``: see the env),
    keyed by N; and the envs to close."""
    import gymnasium as gym

    kwargs = {} if sim_dt is None else {"sim_dt": sim_dt}
    runs, envs = {}, []
    for n in sizes:
        env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                           num_threads=num_threads, **kwargs)
        env.reset(seed=seed)
        steps = max(env_steps // n, 10)
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1, 1, (steps, n, 4)).astype(np.float32)
        env.step(actions[0])  # first call: load or compile the kernel

        def run(env=env, actions=actions, n=n) -> int:
            for a in actions:
                env.step(a)
            return len(actions) * n
        runs[str(n)] = run
        envs.append(env)
    return runs, envs


#: The varied worlds of the bench: the mixed terrain at difficulty 1, every randomization
#: and pushes. The pushes come every 0.2-0.5 s: under the bench's random actions most
#: episodes end within a second, and pushes 3-5 s apart would never act.
WORLDS = {"terrain": {"family": "mixed", "difficulty": 1.0},
          "randomize": {"mass": 0.15, "friction": (0.5, 1.5), "ground_stiffness": (0.5, 2.0),
                        "motor_strength": (0.7, 1.0), "latency": (0, 2), "obs_noise": 0.01},
          "pushes": {"interval": (0.2, 0.5), "impulse": (0.0, 30.0), "duration": 0.1,
                     "direction": "both"}}


def worlds_runs(n: int, env_steps: int, sim_dt: float | None, seed: int = 0) -> tuple[dict, list]:
    """Runs of the vector env at N = ``n``, plain and with :data:`WORLDS`."""
    import gymnasium as gym

    kwargs = {} if sim_dt is None else {"sim_dt": sim_dt}
    runs, envs = {}, []
    for name, extra in (("plain", {}), ("varied", WORLDS)):
        env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                           **kwargs, **extra)
        env.reset(seed=seed)
        steps = max(env_steps // n, 10)
        actions = np.random.default_rng(seed).uniform(-1, 1, (steps, n, 4)).astype(np.float32)
        env.step(actions[0])

        def run(env=env, actions=actions, n=n) -> int:
            for a in actions:
                env.step(a)
            return len(actions) * n
        runs[name] = run
        envs.append(env)
    return runs, envs


def terrain_reset_time(resets: int = 2000, seed: int = 0) -> dict:
    """Median and worst time (ms, over 20 blocks) of a single-env reset that builds a new
    mixed terrain at difficulty 1 (the env through ``.unwrapped``), and of a plain reset."""
    import gymnasium as gym

    out = {}
    for name, extra in (("terrain_reset_ms", {"terrain": WORLDS["terrain"]}),
                        ("plain_reset_ms", {})):
        env = gym.make(ENV_ID, **extra).unwrapped
        env.reset(seed=seed)
        blocks = []
        for _ in range(20):
            t = time.perf_counter()
            for _ in range(resets // 20):
                env.reset()
            blocks.append((time.perf_counter() - t) / (resets // 20) * 1e3)
        out[name] = {"median": statistics.median(blocks), "worst": max(blocks)}
        env.close()
    return out


def walker_run(steps: int, seed: int = 0):
    """A run of Walker2d-v5 through gym.make and the env, or (None, None) without mujoco."""
    try:
        import gymnasium as gym
        env = gym.make(WALKER_ID)
    except Exception as exc:   # mujoco missing or broken: the comparison is optional
        print(f"Walker2d-v5 left out ({type(exc).__name__}: {exc}); it needs mujoco: "
              f'pip install "biped-env[bench]"', file=sys.stderr)
        return None, None
    return _env_loop(env, steps, seed), env


def accuracy(sim_dt: float | None) -> dict:
    """Issue 2's accuracy criteria on the compiled backend, and compiled vs reference."""
    from biped_env.physics import scenarios
    from biped_env.physics.params import make_params
    from biped_env.physics.simulator import SimState, Simulator

    e0, e1 = scenarios.free_flight(sim_dt=sim_dt, backend="compiled")
    drop = scenarios.drop_test(sim_dt=sim_dt, backend="compiled")
    fine = scenarios.drop_test(sim_dt=1e-5, backend="compiled")
    out = {
        "sim_dt": scenarios.drop_params(sim_dt).sim_dt,
        "free_flight_energy_drift_rel": abs(e1 - e0) / abs(e0),
        "drop_statics_error_rel": drop.statics_error,
        "drop_vs_1e-5_max_angle_rad": float(np.abs(drop.coordinates[:, 2:]
                                                   - fine.coordinates[:, 2:]).max()),
        "drop_vs_1e-5_max_position_m": float(np.abs(drop.coordinates[:, :2]
                                                    - fine.coordinates[:, :2]).max()),
    }
    # compiled against reference: 1 s from the report's initial state, smooth moments
    p = make_params(sim_dt=sim_dt)
    ref, fast = Simulator(p, "reference"), Simulator(p, "compiled")
    init = p.initstate
    a = b = SimState(init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy())
    step_diff = traj_diff = 0.0
    for k in range(100):
        t = k * p.st
        m = np.array([15 * np.sin(2 * np.pi * t), -15 * np.sin(2 * np.pi * t),
                      4 * np.cos(5 * t), 2.0])
        a_next = ref.step(a, m)
        one = fast.step(a, m)
        b = fast.step(b, m)
        ra = np.concatenate([a_next.coordinates, a_next.speeds, a_next.gcstate])
        step_diff = max(step_diff, float(np.abs(
            np.concatenate([one.coordinates, one.speeds, one.gcstate]) - ra).max()))
        traj_diff = max(traj_diff, float(np.abs(
            np.concatenate([b.coordinates, b.speeds, b.gcstate]) - ra).max()))
        a = a_next
    out["compiled_vs_reference_step_max"] = step_diff
    out["compiled_vs_reference_1s_max"] = traj_diff
    return out


def stability(sim_dt: float | None, steps: int, seeds: int = 1, n: int = 100) -> dict:
    """Diverged steps in ``steps`` env steps of random and of bang-bang actions for each of
    ``seeds`` seeds (none expected), run on ``n`` envs of the vector env."""
    import gymnasium as gym

    kwargs = {} if sim_dt is None else {"sim_dt": sim_dt}
    out = {}
    for kind in ("random", "bang_bang"):
        env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
        diverged = done = 0
        for seed in range(seeds):
            env.reset(seed=seed)
            rng = np.random.default_rng(seed)
            for _ in range(max(steps // n, 1)):
                a = rng.uniform(-1.0, 1.0, (n, 4))
                if kind == "bang_bang":
                    a = np.sign(a)
                _, _, _, _, info = env.step(a.astype(np.float32))
                if "diverged" in info:
                    diverged += int((info["diverged"] & info["_diverged"]).sum())
                done += n
        out[f"{kind}_diverged_steps"] = diverged
        out[f"{kind}_steps"] = done
        env.close()
    return out


def exploration_accuracy(sim_dt: float | None, steps: int, fine_dt: float = 1e-4,
                         floor_dt: float = 5e-5, seed: int = 0) -> dict:
    """The one-step error under the actions a learning agent explores: ``steps`` env steps of
    uniform random and of bang-bang (+-1) actions, episodes reset when they end; from each
    state before a step, the same step is also taken at ``sim_dt = fine_dt``, and the
    mechanical energies after the two are compared (J). ``floor_dt``: the same figures for
    ``floor_dt`` against ``fine_dt`` on the first tenth of the states, the noise floor of
    the comparison itself (its branch switches at slightly different instants)."""
    import gymnasium as gym

    from biped_env.physics import dynamics
    from biped_env.physics.params import make_params
    from biped_env.physics.simulator import SimState, Simulator

    kwargs = {} if sim_dt is None else {"sim_dt": sim_dt}
    fine = Simulator(make_params(sim_dt=fine_dt), "compiled")
    floor = Simulator(make_params(sim_dt=floor_dt), "compiled")
    out = {"steps": steps, "fine_dt": fine_dt}
    for kind in ("uniform", "bang_bang"):
        env = gym.make(ENV_ID, **kwargs).unwrapped
        robot = env.params.robot
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        errors, floors = np.empty(steps), []
        for k in range(steps):
            a = rng.uniform(-1.0, 1.0, 4)
            if kind == "bang_bang":
                a = np.sign(a)
            x0 = env._x.copy()
            start = SimState(x0[0:7], x0[7:14], x0[14:18])
            _, _, terminated, _, _ = env.step(a)
            e = dynamics.energy(env._x[0:7], env._x[7:14], robot)
            ref = fine.step(start, env.max_torque * a)
            e_ref = dynamics.energy(ref.coordinates, ref.speeds, robot)
            errors[k] = e - e_ref
            if k < steps // 10:
                other = floor.step(start, env.max_torque * a)
                floors.append(dynamics.energy(other.coordinates, other.speeds, robot) - e_ref)
            if terminated:
                env.reset(seed=int(rng.integers(2 ** 31)))
        env.close()
        err, fl = np.abs(errors), np.abs(np.array(floors))
        out[kind] = {"over_1J_fraction": float(np.mean(err > 1.0)),
                     "over_5J_steps": int(np.sum(err > 5.0)), "worst_J": float(err.max()),
                     "mean_abs_J": float(err.mean()),
                     "energy_lost_fraction_of_over_1J": float(np.mean(errors[err > 1.0] < 0))
                     if np.any(err > 1.0) else 0.0,
                     "floor_over_1J_fraction": float(np.mean(fl > 1.0)),
                     "floor_worst_J": float(fl.max())}
    return out


_STARTUP = """
import time
t0 = time.perf_counter()
import gymnasium as gym
import numpy as np
import biped_env
vector = {vector}
if vector:
    env = gym.make_vec("biped_env/FiveLinkBiped-v0", num_envs=4, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    env.step(np.zeros((4, 4), np.float32))
else:
    env = gym.make("biped_env/FiveLinkBiped-v0")
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
print(time.perf_counter() - t0)
"""


def _counting(step: Callable, total: dict[str, int]) -> Callable:
    """``Simulator.step`` that also adds its counts (solves, splits, rejects, placed) into
    ``total``."""
    def counted(state, moments, counts=None):
        c: dict = {}
        new = step(state, moments, c)
        for k in total:
            total[k] += c[k]
        if counts is not None:
            counts.update(c)
        return new
    return counted


def solve_breakdown(steps: int, sim_dt: float | None, seed: int = 0) -> dict:
    """Where a step's substep solves go, per env step over ``steps`` steps of the reference
    backend (the compiled one runs the same algorithm, solve for solve): the pieces kept,
    the tries split at a branch switch and the tries rejected by the error control (and the
    probes placed from a bracket, which cost no solve), under uniform random actions,
    bang-bang actions and the PD controller's walk (episodes reset as they end)."""
    import gymnasium as gym

    from biped_env.tool.policies import load_policy

    out = {}
    for kind in ("uniform", "bang_bang", "pd"):
        env = gym.make(ENV_ID, backend="reference", **({} if sim_dt is None else {"sim_dt": sim_dt}))
        bare = env.unwrapped
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        policy = load_policy("pd", bare) if kind == "pd" else None
        memory = None
        total = {"solves": 0, "splits": 0, "rejects": 0, "placed": 0}
        bare._sim.step = _counting(bare._sim.step, total)
        solves = 0     # the env's own count, to see that every step went through the counter
        for _ in range(steps):
            if kind == "uniform":
                a = rng.uniform(-1.0, 1.0, 4)
            elif kind == "bang_bang":
                a = rng.choice([-1.0, 1.0], 4)
            else:
                a, memory = policy.predict(obs, memory)
            obs, _, term, trunc, info = env.step(a)
            solves += info["substeps"]
            if term or trunc:
                obs, _ = env.reset()
                memory = None
        env.close()
        if solves != total["solves"]:
            raise RuntimeError(f"solve_breakdown: counted {total['solves']} solves, the env "
                               f"reported {solves}: a step bypassed the counter")
        per = {k: v / steps for k, v in total.items()}
        per["kept"] = per["solves"] - per["splits"] - per["rejects"]
        out[kind] = per
    return out


def startup(vector: bool = False) -> dict:
    """Seconds from a fresh process's start to its first step: cold (empty numba cache) and
    warm (that cache again); ``in_process`` excludes the interpreter's own start."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for name in ("cold", "warm"):
            t = time.perf_counter()
            done = subprocess.run([sys.executable, "-c", _STARTUP.format(vector=vector)],
                                  env=env, capture_output=True, text=True, check=True)
            out[name] = time.perf_counter() - t
            out[f"{name}_in_process"] = float(done.stdout.strip().splitlines()[-1])
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"
    return str(v)


def run(args: argparse.Namespace) -> dict:
    sizes = [int(s) for s in args.sizes.split(",") if s]
    res: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0],
                                       "load_average_before": list(os.getloadavg())}}
    # every speed run once per round (round_robin), ratios to Walker2d-v5 within each round
    single, envs = single_env_runs(args.steps, args.sim_dt)
    vector, more = vector_env_runs(sizes, args.vector_env_steps, args.sim_dt)
    envs += more
    one, more = vector_env_runs(sizes, args.vector_env_steps, args.sim_dt, num_threads=1)
    envs += more
    runs = {**{f"single/{k}": v for k, v in single.items()},
            **{f"vector/{k}": v for k, v in vector.items()},
            **{f"one_thread/{k}": v for k, v in one.items()}}
    if args.worlds_size:
        wr, more = worlds_runs(args.worlds_size, args.vector_env_steps, args.sim_dt)
        envs += more
        runs.update({f"worlds/{k}": v for k, v in wr.items()})
    walker, wenv = (None, None) if args.no_walker else walker_run(args.steps)
    if walker is not None:
        runs["walker"] = walker
        envs.append(wenv)
    rounds = round_robin(runs, args.repeats)
    for env in envs:
        env.close()
    res["single_env_steps_per_s"] = {k: _medians(rounds[f"single/{k}"]) for k in single}
    res["vector_env_steps_per_s"] = {k: _medians(rounds[f"vector/{k}"]) for k in vector}
    res["vector_env_one_thread_steps_per_s"] = {k: _medians(rounds[f"one_thread/{k}"]) for k in one}
    if args.worlds_size:
        plain, varied = rounds["worlds/plain"], rounds["worlds/varied"]
        res["worlds"] = {
            "num_envs": args.worlds_size, "spec": WORLDS,
            "plain_steps_per_s": _medians(plain), "varied_steps_per_s": _medians(varied),
            "ratio": {kind: float(statistics.median(v[j] / p[j] for v, p in zip(varied, plain)))
                      for j, kind in enumerate(("wall", "cpu"))},
            "rounds": {"plain": [list(r) for r in plain], "varied": [list(r) for r in varied]},
            **terrain_reset_time()}
    if walker is not None:
        res["walker2d_v5_steps_per_s"] = _medians(rounds["walker"])
        compared = {"single_env_gym_make": "single/gym_make",
                    **{f"vector_{n}": f"vector/{n}" for n in vector},
                    **{f"vector_{n}_one_thread": f"one_thread/{n}" for n in one}}
        res["ratio_to_walker2d"] = {
            kind: {name: float(statistics.median(
                r[j] / w[j] for r, w in zip(rounds[key], rounds["walker"])))
                for name, key in compared.items()}
            for j, kind in enumerate(("wall", "cpu"))}
        res["rounds"] = {k: [list(r) for r in v] for k, v in rounds.items()}
    else:
        res["walker2d_v5_steps_per_s"] = None
    if not args.no_accuracy:
        res["accuracy"] = accuracy(args.sim_dt)
        if args.stability_steps:
            res["accuracy"].update(stability(args.sim_dt, args.stability_steps,
                                             args.stability_seeds))
        if args.exploration_steps:
            res["exploration_accuracy"] = exploration_accuracy(args.sim_dt,
                                                               args.exploration_steps)
    if args.work_steps:
        res["solves_per_step"] = solve_breakdown(args.work_steps, args.sim_dt)
    if not args.no_startup:
        res["startup_s"] = {"single_env": startup(False), "vector_env": startup(True)}
    res["machine"]["load_average_after"] = list(os.getloadavg())
    return res


def print_table(res: dict) -> None:
    rows: list[tuple[str, Any, Any]] = []
    head = ("", "wall", "per CPU-s")

    def rate(name, r):
        rows.append((name, None if r is None else r["wall"], None if r is None else r["cpu"]))
    for k, v in res["single_env_steps_per_s"].items():
        rate("single env, gym.make (steps/s)" if k == "gym_make"
             else f"  {k.replace('_', ' ')} (steps/s)", v)
    for n, v in res["vector_env_steps_per_s"].items():
        rate(f"vector env, N = {n} (env steps/s)", v)
    for n, v in res["vector_env_one_thread_steps_per_s"].items():
        rate(f"vector env, N = {n}, one thread (env steps/s)", v)
    rate("Walker2d-v5, gym.make (steps/s)", res["walker2d_v5_steps_per_s"])
    w = res.get("worlds")
    if w:
        n = w["num_envs"]
        rate(f"vector env, N = {n}, plain (env steps/s)", w["plain_steps_per_s"])
        rate(f"vector env, N = {n}, varied worlds (env steps/s)", w["varied_steps_per_s"])
        rows.append(("varied worlds / plain", round(w["ratio"]["wall"], 3),
                     round(w["ratio"]["cpu"], 3)))
        rows.append(("single-env reset with a new terrain, median / worst (ms)",
                     round(w["terrain_reset_ms"]["median"], 3),
                     round(w["terrain_reset_ms"]["worst"], 3)))
    ratios = res.get("ratio_to_walker2d", {})
    for k in ratios.get("wall", {}):
        rows.append((f"ratio to Walker2d-v5: {k.replace('_', ' ')}", round(ratios["wall"][k], 2),
                     round(ratios["cpu"][k], 2)))
    for k, v in res.get("accuracy", {}).items():
        rows.append((f"accuracy: {k}", f"{v:.3g}", ""))
    expl = res.get("exploration_accuracy")
    if expl:
        for kind in ("uniform", "bang_bang"):
            d = expl[kind]
            rows.append((f"one step vs sim_dt {expl['fine_dt']:g}, {kind.replace('_', '-')}: "
                         f"|dE| > 1 J (% of {expl['steps']})",
                         f"{100 * d['over_1J_fraction']:.2f}",
                         f"floor {100 * d['floor_over_1J_fraction']:.2f}"))
            rows.append((f"  {kind.replace('_', '-')}: steps > 5 J, worst (J)",
                         f"{d['over_5J_steps']}, {d['worst_J']:.1f}",
                         f"floor {d['floor_worst_J']:.1f}"))
    for kind, d in res.get("solves_per_step", {}).items():
        rows.append((f"solves per step, {kind.replace('_', '-')}: kept / split at a switch / "
                     f"rejected (probes placed without a try)", f"{d['solves']:.2f}",
                     f"{d['kept']:.1f}/{d['splits']:.1f}/{d['rejects']:.2f} ({d['placed']:.2f})"))
    for which, d in res.get("startup_s", {}).items():
        for k, v in d.items():
            rows.append((f"start-up {which.replace('_', ' ')}: {k.replace('_', ' ')} (s)",
                         round(v, 2), ""))
    load = res["machine"]
    rows.append(("load average before, after", " ".join(f"{x:.1f}" for x in load["load_average_before"][:1]
                                                         + load["load_average_after"][:1]), ""))
    width = max(len(r[0]) for r in rows)
    print(f"{head[0]:<{width}}  {head[1]:>12}  {head[2]:>12}")
    for name, a, b in rows:
        print(f"{name:<{width}}  {_fmt(a):>12}  {_fmt(b):>12}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m biped_env.tool.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=20000, help="single-env steps per repeat")
    ap.add_argument("--vector-env-steps", type=int, default=100000,
                    help="env steps per repeat of each vector env (N per vector step)")
    ap.add_argument("--sizes", default="1,16,256,1024", help="vector env sizes, comma-separated")
    ap.add_argument("--repeats", type=int, default=5, help="rounds; the median is reported")
    ap.add_argument("--sim-dt", type=float, default=None, help="substep (s); default the parameter file's")
    ap.add_argument("--stability-steps", type=int, default=100000,
                    help="env steps of random and of bang-bang actions checked for divergence (0: skip)")
    ap.add_argument("--stability-seeds", type=int, default=1,
                    help="seeds of --stability-steps each (e.g. 20 seeds of 1.25e6 for 5e7 steps)")
    ap.add_argument("--exploration-steps", type=int, default=20000,
                    help="env steps of uniform and of bang-bang actions whose one-step energy is "
                         "compared with a 0.1 ms step from the same state (0: skip)")
    ap.add_argument("--work-steps", type=int, default=300,
                    help="reference-backend env steps of uniform, bang-bang and PD actions whose "
                         "substep solves are split into kept, split at a switch and rejected "
                         "(0: skip)")
    ap.add_argument("--json", default="runs/bench.json", help="where to write the figures")
    ap.add_argument("--worlds-size", type=int, default=256,
                    help="N of the varied-worlds vector env against the plain one (0: skip)")
    ap.add_argument("--no-walker", action="store_true", help="skip Walker2d-v5")
    ap.add_argument("--no-accuracy", action="store_true", help="skip the accuracy runs")
    ap.add_argument("--no-startup", action="store_true", help="skip the start-up subprocesses")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.vector_env_steps < 1:
        ap.error("--steps, --repeats and --vector-env-steps must be positive")
    res = run(args)
    res["arguments"] = vars(args)
    print_table(res)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=2))
    print(f"figures written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
