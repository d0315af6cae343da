"""Threads of the native vector env and of torch: the rule the training script applies, and
the measurement it was chosen by.

    python -m training.threads [--sizes 16 256] [--seconds 1.5] [--rounds 3] [--json out.json]

steps the vector env in fresh processes, each with one way of running its threads, on this
host as it is ("idle") and with a second process keeping one core busy ("busy"), and prints
env steps/s (medians over rounds taken in turns, so every way sees the same drift in the
host's load). The ways:

- ``sync``: Gymnasium's ``SyncVectorEnv`` of ``gym.make`` envs (the bar to clear);
- ``default``: the native vector env at its defaults;
- ``one``: the native vector env with ``num_threads=1`` (one compiled loop);
- ``omp``, ``omp_passive``, ``workqueue``: the native env on all cores, numba's OpenMP
  threading layer with its default wait policy (threads spin after a parallel region
  before sleeping), with ``OMP_WAIT_POLICY=passive``, and numba's own workqueue layer;
- ``*_torch``: the same with a torch forward pass of a 64x64 policy on the N observations
  between env steps, torch on all cores (what PPO's rollout does).

The rule that came out of it (:data:`THREAD_RULE`, :func:`thread_plan`) and the figures
are in training/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

from biped_env.util.atomic import atomic_write_text

ENV_ID = "biped_env/FiveLinkBiped-v0"

#: way -> (environment variables of the child, num_threads, vectorization)
WAYS: dict[str, tuple[dict[str, str], int | str | None, str]] = {
    "sync": ({}, None, "sync"),
    "default": ({}, "default", "native"),
    "one": ({}, 1, "native"),
    "omp": ({"NUMBA_THREADING_LAYER": "omp"}, None, "native"),
    "omp_passive": ({"NUMBA_THREADING_LAYER": "omp", "OMP_WAIT_POLICY": "passive"}, None, "native"),
    "workqueue": ({"NUMBA_THREADING_LAYER": "workqueue"}, None, "native"),
}


#: The rule, as ``python -m training.train --help`` states it.
THREAD_RULE = """\
thread rule: torch and the native vector env take turns (the rollout steps the envs and
runs the policy, then the learner runs torch), so the script sets both together:
  --torch-threads T (default 1) and --env-threads E (default 1, the vector env's own
  default), each at most the cores this process may use; when T or E is above 1 and
  OMP_WAIT_POLICY is not set, the script sets OMP_WAIT_POLICY=passive before torch and
  numba start their thread pools, so that an idle pool sleeps instead of spinning on the
  cores the other one needs. Measured on 2 cores (training/README.md): a second torch
  thread that spins between policy calls cut the rollout to a tenth; with one thread each
  nothing spins, and a second core gains little on a host that other work keeps busy."""


def thread_plan(torch_threads: int | None, env_threads: int | None,
                cores: int | None = None) -> tuple[int, int, bool]:
    """:data:`THREAD_RULE`: (torch threads, vector-env threads, whether to make OpenMP's
    waiting passive).

    torch_threads / env_threads: what the user asked for (None: the default, 1);
    cores: the cores this process may use (None: ``os.sched_getaffinity``)."""
    if cores is None:
        try:
            cores = len(os.sched_getaffinity(0))
        except AttributeError:  # not on Linux
            cores = os.cpu_count() or 1
    for name, v in (("--torch-threads", torch_threads), ("--env-threads", env_threads)):
        if v is not None and (isinstance(v, bool) or int(v) != v or v < 1):
            raise ValueError(f"{name} must be a whole number >= 1, got {v!r}")
    t = min(1 if torch_threads is None else int(torch_threads), cores)
    e = min(1 if env_threads is None else int(env_threads), cores)
    return t, e, max(t, e) > 1


def apply_thread_plan(torch_threads: int | None, env_threads: int | None) -> tuple[int, int]:
    """Apply :func:`thread_plan` before torch is imported: set ``OMP_WAIT_POLICY=passive``
    where the rule says so (and the user has not set it); returns (torch threads, env threads)."""
    t, e, passive = thread_plan(torch_threads, env_threads)
    if passive:
        os.environ.setdefault("OMP_WAIT_POLICY", "passive")
    return t, e


# --------------------------------------------------------------------------------------
# Measurement
# --------------------------------------------------------------------------------------
def _child(way: str, n: int, seconds: float, with_torch: bool) -> dict[str, Any]:
    """Run in a fresh process (its environment set by :data:`WAYS`): env steps/s of one way."""
    import gymnasium as gym
    import numpy as np

    import biped_env  # noqa: F401

    _, threads, kind = WAYS[way]
    if kind == "sync":
        env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync")
    else:
        kw = {} if threads == "default" else {"num_threads": threads}
        env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (64, n, 4)).astype(np.float32)
    policy = None
    if with_torch:
        import torch
        torch.set_num_threads(os.cpu_count() or 1)
        policy = torch.nn.Sequential(torch.nn.Linear(obs.shape[1], 64), torch.nn.Tanh(),
                                     torch.nn.Linear(64, 64), torch.nn.Tanh(), torch.nn.Linear(64, 4))

    def one_step(k: int) -> None:
        nonlocal obs
        if policy is not None:
            import torch
            with torch.no_grad():
                policy(torch.as_tensor(obs, dtype=torch.float32))
        obs, *_ = env.step(actions[k % 64])

    for k in range(8):  # load the kernel, start the threads
        one_step(k)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        one_step(steps)
        steps += 1
    rate = steps * n / (time.perf_counter() - t0)
    layer = None
    if kind == "native" and env.unwrapped._parallel:
        import numba
        layer = numba.threading_layer()
    env.close()
    return {"steps_per_s": rate, "layer": layer}


def _busy() -> subprocess.Popen:
    """A second process keeping one core busy (a pure-Python loop)."""
    return subprocess.Popen([sys.executable, "-c", "while True:\n    pass\n"])


def measure(sizes: list[int], seconds: float, rounds: int, ways: list[str],
            log=print) -> dict[str, Any]:
    """{condition: {way: {N: median steps/s}}} for condition idle and busy; each (way, N)
    once per round, in turns, each in a fresh process."""
    out: dict[str, Any] = {}
    for condition in ("idle", "busy"):
        busy = _busy() if condition == "busy" else None
        try:
            samples: dict[str, dict[int, list[float]]] = {w: {n: [] for n in sizes} for w in ways}
            for _ in range(rounds):
                for n in sizes:
                    for w in ways:
                        base, with_torch = (w[:-6], True) if w.endswith("_torch") else (w, False)
                        env = {**os.environ, **WAYS[base][0]}
                        cmd = [sys.executable, "-m", "training.threads", "--child", base, str(n),
                               str(seconds)] + (["--torch"] if with_torch else [])
                        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
                        if res.returncode != 0:
                            raise RuntimeError(f"{w} N={n}: {res.stderr[-2000:]}")
                        r = json.loads(res.stdout.strip().splitlines()[-1])
                        samples[w][n].append(r["steps_per_s"])
                        if log:
                            log(f"{condition:5s} {w:18s} N={n:4d} {r['steps_per_s']:10.0f} steps/s"
                                + (f" ({r['layer']})" if r["layer"] else ""))
            out[condition] = {w: {str(n): statistics.median(v) for n, v in d.items()} for w, d in samples.items()}
        finally:
            if busy is not None:
                busy.kill()
                busy.wait()
    return out


def print_table(res: dict[str, Any], sizes: list[int]) -> None:
    ways = list(next(iter(res.values())))
    head = "| way | " + " | ".join(f"{c} N={n}" for c in res for n in sizes) + " |"
    print(head)
    print("|---|" + "---:|" * (len(res) * len(sizes)))
    for w in ways:
        cells = []
        for c in res:
            for n in sizes:
                v = res[c][w][str(n)]
                sync = res[c].get("sync", {}).get(str(n))
                cells.append(f"{v:,.0f}" + (f" ({v / sync:.1f}x)" if sync and w != "sync" else ""))
        print(f"| {w} | " + " | ".join(cells) + " |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.threads", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[16, 256])
    p.add_argument("--seconds", type=float, default=1.5, help="timed seconds per measurement")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--ways", nargs="+", default=["sync", "one", "omp", "omp_passive", "workqueue",
                                                 "one_torch", "omp_torch", "omp_passive_torch",
                                                 "workqueue_torch"])
    p.add_argument("--json", default=None, help="write the figures here")
    p.add_argument("--child", nargs=3, default=None, help=argparse.SUPPRESS)
    p.add_argument("--torch", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        print(json.dumps(_child(a.child[0], int(a.child[1]), float(a.child[2]), a.torch)))
        return 0
    for w in a.ways:
        base = w.removesuffix("_torch")
        if base not in WAYS:
            p.error(f"unknown way {w!r}; known: {sorted(WAYS)} (each also with _torch)")
    if any(n < 1 for n in a.sizes) or a.rounds < 1 or a.seconds <= 0:
        p.error("--sizes, --rounds and --seconds must be positive")
    res = measure(a.sizes, a.seconds, a.rounds, a.ways)
    print_table(res, a.sizes)
    if a.json:
        atomic_write_text(a.json, json.dumps({"sizes": a.sizes, "seconds": a.seconds, "rounds": a.rounds,
                                              "results": res}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
