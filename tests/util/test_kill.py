"""kill -9 loops: a writer killed at any moment leaves the previous file intact or the new
one complete.

Each loop kills a writer 20 times (SIGKILL, at a random moment of its run) and then checks
the target: it must read back, and be either the file that was there before or the
complete new one. The tools (``biped-sim teach``, ``biped-sim demo --json``,
``python -m baselines.evaluate --json``) are killed at random moments of their whole run;
harness processes that write the same files in a loop, through the same functions
(``baselines.cr.save_model``, the JSON writers' ``atomic_write_text``, training's
``write_curve_row``), are killed while they write, most kills landing inside a write.

Run as a script for the figures: ``python tests/util/test_kill.py [KILLS]``.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from collections.abc import Callable

import numpy as np
import pytest

KILLS = 20
ROOT = Path(__file__).resolve().parents[2]


def _env() -> dict[str, str]:
    return {**os.environ, "MPLBACKEND": "Agg",
            "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _parts(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".part" in p.name)


def kill_loop(cmd: list[str], cwd: Path, check: Callable[[], str], kills: int = KILLS,
              window: float = 1.0, ready: str | None = None) -> dict:
    """Start ``cmd`` and SIGKILL it after a random delay in [0, ``window``] s (counted from
    the line ``ready`` on its stdout, if given), until ``kills`` runs were killed alive;
    after each, ``check()`` says which file is there ("old" or "new"; it raises if neither).
    Returns the counts and the temporary files killed writes left (removed by the next)."""
    rng = random.Random(17)
    counts = {"kills": 0, "exited_first": 0, "old": 0, "new": 0, "parts_left": 0}
    while counts["kills"] < kills:
        before = set(_parts(cwd))
        proc = subprocess.Popen(cmd, cwd=cwd, env=_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True)
        if ready is not None:
            line = proc.stdout.readline()
            assert ready in line, f"{cmd}: {line!r}"
        time.sleep(rng.uniform(0.0, window))
        alive = proc.poll() is None
        if alive:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        counts["kills" if alive else "exited_first"] += 1
        counts[check()] += 1
        counts["parts_left"] += bool(set(_parts(cwd)) - before)  # killed inside a write
    return counts


def _timed(cmd: list[str], cwd: Path) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, env=_env(), check=True, capture_output=True, timeout=600)
    return time.perf_counter() - t


# -- the tools ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pd_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("kill")
    subprocess.run([sys.executable, "-m", "biped_env.tool.cli", "simulate", "--controller", "pd",
                    "--seconds", "3", "--out", "pd.npz"], cwd=d, env=_env(), check=True,
                   capture_output=True, timeout=600)
    return d / "pd.npz"


def _teach(data: Path, out: str, nop: int) -> list[str]:
    return [sys.executable, "-m", "biped_env.tool.cli", "teach", str(data), "--out", out,
            "--Nop", str(nop), "--n", "4", "--starti", "1", "--variant", "report"]


def run_teach(folder: Path, data: Path, kills: int = KILLS) -> dict:
    from baselines.cr import load_model
    subprocess.run(_teach(data, "old.npz", 2), cwd=folder, env=_env(), check=True,
                   capture_output=True, timeout=600)
    seconds = _timed(_teach(data, "new.npz", 3), folder)
    old, new = (load_model(folder / n) for n in ("old.npz", "new.npz"))
    target = folder / "model.npz"
    target.write_bytes((folder / "old.npz").read_bytes())

    def same(a, b) -> bool:
        return len(a[0]) == len(b[0]) and all(
            np.array_equal(getattr(x, f), getattr(y, f)) for x, y in zip(a[0], b[0])
            for f in ("Cu0", "Cy0", "Pxx0", "Rxu0", "Ryz0"))

    def check() -> str:
        got = load_model(target)   # raises if damaged
        if same(got, new):
            target.write_bytes((folder / "old.npz").read_bytes())  # the next try replaces it again
            return "new"
        assert same(got, old), "neither the previous model nor the new one"
        return "old"

    return {"seconds": round(seconds, 2),
            **kill_loop(_teach(data, "model.npz", 3), folder, check, kills, window=seconds)}


def _json_check(target: Path, old_text: str, complete: Callable[[dict], bool]) -> Callable[[], str]:
    def check() -> str:
        text = target.read_text()
        if text == old_text:
            return "old"
        doc = json.loads(text)      # raises if half written
        assert complete(doc), "a JSON file that is neither the previous nor a complete new one"
        target.write_text(old_text)
        return "new"
    return check


def run_evaluate(folder: Path, kills: int = KILLS) -> dict:
    cmd = [sys.executable, "-m", "baselines.evaluate", "--policy", "pd", "--seconds", "0.3",
           "--episodes", "1", "--json", "ev.json"]
    seconds = _timed(cmd, folder)
    old = json.dumps({"previous": True, "pad": "x" * 1000})
    (folder / "ev.json").write_text(old)
    check = _json_check(folder / "ev.json", old, lambda d: "results" in d and "config" in d)
    return {"seconds": round(seconds, 2), **kill_loop(cmd, folder, check, kills, window=seconds)}


def run_demo(folder: Path, kills: int = KILLS) -> dict:
    cmd = [sys.executable, "-m", "biped_env.tool.cli", "demo", "--seconds", "0.3", "--no-progress",
           "--width", "64", "--height", "48", "--json", "metrics.json"]
    seconds = _timed(cmd, folder)
    old = json.dumps({"previous": True})
    (folder / "metrics.json").write_text(old)
    json_check = _json_check(folder / "metrics.json", old, lambda d: len(d) > 3)

    def check() -> str:
        from biped_env.tool.simdata import load
        load(folder / "demo.npz")   # the data written before the metrics: always whole
        return json_check()

    return {"seconds": round(seconds, 2), **kill_loop(cmd, folder, check, kills, window=seconds)}


# -- harnesses: the same writers in a loop, killed mid-write ---------------------------------------
_SAVE_LOOP = textwrap.dedent("""
    import sys
    from baselines.cr import DEFAULT_MODEL_FILE, load_model, save_model
    model, dp = load_model(DEFAULT_MODEL_FILE)
    big = model * 20            # 400 local models: a 1.3 MB file, a write of some ms
    print("ready", flush=True)
    i = 0
    while True:
        save_model("model.npz", big if i % 2 else model, dp)
        i += 1
""")

_JSON_LOOP = textwrap.dedent("""
    import json
    from biped_env.util.atomic import atomic_write_text
    docs = [json.dumps({"version": v, "rows": [[v] * 50] * 20000}, indent=2) for v in (1, 2)]
    print("ready", flush=True)
    i = 0
    while True:
        atomic_write_text("record.json", docs[i % 2])
        i += 1
""")

_CURVE_LOOP = textwrap.dedent("""
    import os
    from training.train import read_curve, write_curve_row
    i = len(read_curve("curve.csv")["timesteps"]) if os.path.exists("curve.csv") else 0
    print("ready", flush=True)
    while True:
        write_curve_row("curve.csv", {"timesteps": i, "mean_reward": 0.5 * i, "std_reward": 1.0,
                                      "mean_ep_length": 10.0, "min_ep_length": 5,
                                      "mean_distance_m": 0.25, "wall_s": 1.0})
        i += 1
""")


def run_save_model_loop(folder: Path, kills: int = KILLS) -> dict:
    from baselines.cr import DEFAULT_MODEL_FILE, load_model
    small = len(load_model(DEFAULT_MODEL_FILE)[0])

    def check() -> str:
        n = len(load_model(folder / "model.npz")[0])
        assert n in (small, 20 * small)
        return "new" if n == 20 * small else "old"

    return kill_loop([sys.executable, "-c", _SAVE_LOOP], folder, check, kills, window=0.5,
                     ready="ready")


def run_json_loop(folder: Path, kills: int = KILLS) -> dict:
    def check() -> str:
        doc = json.loads((folder / "record.json").read_text())
        assert doc["version"] in (1, 2) and len(doc["rows"]) == 20000
        return "new" if doc["version"] == 2 else "old"

    return kill_loop([sys.executable, "-c", _JSON_LOOP], folder, check, kills, window=0.5,
                     ready="ready")


def run_curve_loop(folder: Path, kills: int = KILLS) -> dict:
    import csv
    from training.train import CURVE_FIELDS
    with open(folder / "curve.csv", "w", newline="") as fh:  # a long run's curve: 20,000 rows
        w = csv.DictWriter(fh, fieldnames=CURVE_FIELDS)
        w.writeheader()
        for i in range(20000):
            w.writerow({"timesteps": i, "mean_reward": 0.5 * i, "std_reward": 1.0,
                        "mean_ep_length": 10.0, "min_ep_length": 5, "mean_distance_m": 0.25,
                        "wall_s": 1.0})
    last = {"rows": 20000}

    def check() -> str:
        from training.train import read_curve
        c = read_curve(folder / "curve.csv")
        n = len(c["timesteps"])
        np.testing.assert_array_equal(c["timesteps"], np.arange(n))  # whole rows, none lost
        grew = n > last["rows"]
        last["rows"] = n
        return "new" if grew else "old"

    return kill_loop([sys.executable, "-c", _CURVE_LOOP], folder, check, kills, window=0.5,
                     ready="ready")


def _assert_ok(r: dict, kills: int = KILLS) -> None:
    assert r["kills"] == kills
    assert r["old"] + r["new"] == r["kills"] + r["exited_first"]


@pytest.mark.slow
def test_kill_teach(pd_run, tmp_path):
    _assert_ok(run_teach(tmp_path, pd_run))


@pytest.mark.slow
def test_kill_evaluate_json(tmp_path):
    _assert_ok(run_evaluate(tmp_path))


@pytest.mark.slow
def test_kill_demo_json(tmp_path):
    pytest.importorskip("PIL")
    _assert_ok(run_demo(tmp_path))


@pytest.mark.slow
@pytest.mark.parametrize("loop", [run_save_model_loop, run_json_loop, run_curve_loop])
def test_kill_mid_write(loop, tmp_path):
    r = loop(tmp_path)
    _assert_ok(r)
    assert r["parts_left"] > 0, "no kill landed inside a write"
    # the next write removes what the killed ones left
    from biped_env.util.atomic import clean_stale_parts
    for target in ("model.npz", "record.json", "curve.csv"):
        clean_stale_parts(tmp_path / target)
    assert _parts(tmp_path) == []


def main(argv: list[str]) -> int:
    import tempfile
    kills = int(argv[0]) if argv else KILLS
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        subprocess.run([sys.executable, "-m", "biped_env.tool.cli", "simulate", "--controller", "pd",
                        "--seconds", "3", "--out", "pd.npz"], cwd=d, env=_env(), check=True,
                       capture_output=True)
        for name, run in (("biped-sim teach", lambda f: run_teach(f, d / "pd.npz", kills)),
                          ("evaluate --json", lambda f: run_evaluate(f, kills)),
                          ("demo --json", lambda f: run_demo(f, kills)),
                          ("save_model loop", lambda f: run_save_model_loop(f, kills)),
                          ("JSON writer loop", lambda f: run_json_loop(f, kills)),
                          ("curve row loop", lambda f: run_curve_loop(f, kills))):
            folder = d / name.replace(" ", "_")
            folder.mkdir()
            print(f"{name:18s} {run(folder)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main(sys.argv[1:]))
