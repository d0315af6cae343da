"""Missing extras and outputs: every command and module entry point says which extra to
install (exit 2, no traceback) before doing any work; output types are checked and missing
folders made before simulating; the compile notice."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import biped_env
from biped_env.util import extras
from biped_env.envs import warmup

ROOT = Path(__file__).resolve().parents[2]

#: Run ``module`` as ``python -m`` with the named modules made unimportable (as if absent).
BLOCKED_RUN = """
import runpy, sys
for name in {blocked!r}:
    sys.modules[name] = None  # import raises ModuleNotFoundError, as for a missing package
sys.argv = [{module!r}, *{args!r}]
runpy.run_module({module!r}, run_name="__main__", alter_sys=True)
"""


def run_without(blocked, module, *args, cwd):
    code = BLOCKED_RUN.format(blocked=list(blocked), module=module, args=list(args))
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("extras")
    data = biped_env.simulate(__import__("baselines").PDController(), 0.3)
    data.save(d / "run.npz")
    (d / "model.zip").write_bytes(b"not really a zip")
    return d


CASES = [
    (("PIL",), "biped_env.tool.cli", ("demo", "--seconds", "0.1", "--out-dir", "d"), "render", "biped-sim demo"),
    (("matplotlib",), "biped_env.tool.cli", ("view", "run.npz"), "render", "biped-sim view"),
    (("matplotlib",), "biped_env.tool.cli", ("view", "run.npz", "--snapshot", "v.png"), "render", "biped-sim view"),
    (("matplotlib",), "biped_env.tool.cli", ("picture", "run.npz", "--out", "p.png"), "render", "biped-sim picture"),
    (("matplotlib",), "biped_env.tool.cli", ("gui",), "render", "biped-sim gui"),
    (("PIL",), "biped_env.tool.cli", ("video", "run.npz", "--out", "r.gif"), "render", "biped-sim video"),
    (("imageio",), "biped_env.tool.cli", ("video", "run.npz", "--out", "r.mp4"), "render", "biped-sim video"),
    (("stable_baselines3",), "biped_env.tool.cli", ("simulate", "--controller", "model.zip", "--seconds", "0.1"),
     "train", "biped-sim simulate"),
    (("yaml",), "training.train", ("--algo", "ppo", "--timesteps", "10"), "train", "python -m training.train"),
    (("sympy",), "biped_env.physics.derive", (), "dev", "python -m biped_env.physics.derive"),
    (("PIL",), "biped_env.envs.rendering", ("x.png",), "render", "python -m biped_env.envs.rendering"),
]


@pytest.mark.parametrize("blocked, module, args, extra, prog", CASES,
                         ids=[f"{c[1]} {' '.join(c[2][:1])} without {c[0][0]}" for c in CASES])
@pytest.mark.slow
def test_a_missing_extra_says_which_to_install(work, blocked, module, args, extra, prog):
    proc = run_without(blocked, module, *args, cwd=work)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith(f"{prog}: error: ") and line.endswith(f'pip install "biped-env[{extra}]"'), line
    assert "simulating" not in proc.stdout  # said before any work


def test_train_help_needs_no_yaml(work):
    proc = run_without(("yaml",), "training.train", "--help", cwd=work)
    assert proc.returncode == 0 and "--timesteps" in proc.stdout, proc.stderr


def test_require_and_run_main():
    with pytest.raises(extras.MissingExtra, match=r'pip install "biped-env\[render\]"'):
        sys.modules["matplotlib_not_here"] = None
        try:
            extras.EXTRAS["matplotlib_not_here"] = ("matplotlib", "render")
            extras.require("matplotlib_not_here", "drawing")
        finally:
            del extras.EXTRAS["matplotlib_not_here"], sys.modules["matplotlib_not_here"]

    def broken(argv):
        raise ImportError("no module", name="some_unrelated_module")
    with pytest.raises(ImportError):  # not an optional module of ours: the traceback stays
        extras.run_main("prog", broken)


def biped_sim(*args, cwd, env=None):
    return subprocess.run([sys.executable, "-m", "biped_env.tool.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600, env={**os.environ, **(env or {})})


@pytest.mark.slow
def test_outputs_checked_before_simulating_and_folders_made(work):
    for args, message in ((("simulate", "--out", "run.csv"), "unknown data file type '.csv'"),
                          (("demo", "--json", "m.txt"), "unknown metrics file type"),
                          (("teach", "run.npz", "--out", "m.pkl"), "unknown model file type"),
                          (("state", "run.npz", "--at", "0.1", "--out", "s.json"), "unknown state file type")):
        proc = biped_sim(*args, cwd=work)
        assert proc.returncode == 2 and message in proc.stderr, (args, proc.stderr)
        assert "simulating" not in proc.stdout
    proc = biped_sim("simulate", "--seconds", "0.1", "--out", "new/deeper/run.npz", "--no-progress", cwd=work)
    assert proc.returncode == 0 and (work / "new" / "deeper" / "run.npz").is_file(), proc.stderr
    proc = biped_sim("state", "run.npz", "--at", "0.1", "--out", "states/s.toml", cwd=work)
    assert proc.returncode == 0 and (work / "states" / "s.toml").is_file(), proc.stderr


@pytest.mark.slow
def test_demo_makes_its_folder(work):
    proc = biped_sim("demo", "--seconds", "0.2", "--out-dir", "demo/out", "--no-progress", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert (work / "demo" / "out" / "demo.gif").is_file() and (work / "demo" / "out" / "demo.npz").is_file()


def test_warm_kernel_needs_no_compile():
    warmup.warm_up()
    assert warmup.needs_compile("compiled") is False
    assert warmup.needs_compile("reference") is False
    assert warmup.warm_up("reference") == 0.0


@pytest.mark.slow
def test_cold_compile_is_said_once_and_left_out_of_the_figures(tmp_path):
    """An empty numba cache: the first run says it compiles, and its real-time figure is that
    of the stepping alone; a second run with the same cache says nothing."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    first = biped_sim("simulate", "--seconds", "2", "--out", "a.npz", "--no-progress", cwd=tmp_path, env=env)
    assert first.returncode == 0, first.stderr
    lines = first.stdout.splitlines()
    assert lines[0].startswith("compiling the simulator once (about 25 s"), lines
    assert sum("compiling" in line for line in lines) == 1
    used = float(first.stdout.split(" s of time used")[0].rsplit(" in ", 1)[1])
    assert used < 5.0, first.stdout  # 2 s of PD take a fraction of a second once compiled
    second = biped_sim("simulate", "--seconds", "2", "--out", "b.npz", "--no-progress", cwd=tmp_path, env=env)
    assert second.returncode == 0 and "compiling" not in second.stdout, second.stdout
