"""Smoke tests of ``biped-sim``: every command in a subprocess, short runs."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from biped_env.tool.simdata import load
from biped_env.tool.statefile import read_state, states_equal

TESTS = Path(__file__).parent
HOLD = "test_simdata:JointHold"      # test policies, importable with tests/ on the path
CONSTANT = "test_simdata:Constant"


def has(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def biped_sim(*args: str, cwd: Path, ok: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "biped_env.tool.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)
    if ok:
        assert proc.returncode == 0, f"biped-sim {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A folder with a parameter file (the report's posture at rest) and a 0.5 s standing run."""
    d = tmp_path_factory.mktemp("cli")
    (d / "rest.toml").write_text("[initstate]\nspeeds = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n")
    biped_sim("simulate", "--controller", HOLD, "--params", "rest.toml", "--seconds", "0.5",
              "--out", "run.npz", cwd=d)
    return d


def test_console_script_is_installed():
    script = Path(sys.executable).with_name("biped-sim")
    if not script.exists():
        pytest.skip("biped-sim is not installed beside this interpreter (pip install -e .)")
    proc = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for command in ("simulate", "view", "video", "picture", "state", "teach", "demo"):
        assert command in proc.stdout


@pytest.mark.slow
def test_simulate_writes_data_and_prints_the_time_used(work):
    proc = biped_sim("simulate", "--controller", HOLD, "--params", "rest.toml", "--seconds", "0.2",
                     "--out", "short.mat", "--no-progress", cwd=work)
    assert "time used" in proc.stdout and "data written to short.mat" in proc.stdout
    d = load(work / "short.mat")
    assert len(d) == 21 and np.all(d.state[0, 7:14] == 0.0)
    assert d.meta["controller"] == HOLD
    run = load(work / "run.npz")
    assert len(run) == 51 and not run.meta["terminated"]


@pytest.mark.slow
def test_simulate_passes_the_extra_file_to_the_controller(work):
    (work / "extra.toml").write_text("action = [0.25, -0.5, 0.0, 0.125]\n")
    biped_sim("simulate", "--controller", CONSTANT, "--extra", "extra.toml", "--seconds", "0.03",
              "--max-torque", "40", "--out", "extra.npz", cwd=work)
    d = load(work / "extra.npz")
    np.testing.assert_array_equal(d.controls, np.tile([10.0, -20.0, 0.0, 5.0], (len(d), 1)))
    assert "--extra extra.toml" in d.meta["controller"]


@pytest.mark.slow
def test_state_then_resume(work):
    proc = biped_sim("state", "run.npz", "--at", "0.3", "--out", "state.toml", cwd=work)
    assert "sample 30" in proc.stdout
    run = load(work / "run.npz")
    saved = read_state(work / "state.toml")
    assert states_equal(saved, run.state_at(0.3))
    biped_sim("simulate", "--controller", HOLD, "--initstate", "state.toml", "--seconds", "0.1",
              "--out", "resumed.npz", cwd=work)
    resumed = load(work / "resumed.npz")
    assert resumed.t[0] == run.t[30]
    np.testing.assert_array_equal(resumed.state[0], run.state[30])
    np.testing.assert_array_equal(resumed.gcstate[0], run.gcstate[30])


@pytest.mark.slow
def test_view_draws_a_snapshot_headless(work):
    proc = biped_sim("view", "run.npz", "--at", "0.25", "--snapshot", "view.png", cwd=work)
    assert (work / "view.png").stat().st_size > 10_000 and "view.png" in proc.stdout
    proc = biped_sim("view", "run.npz", cwd=work, ok=False)  # Agg: no window
    assert proc.returncode == 2 and "--snapshot" in proc.stderr


@pytest.mark.slow
def test_video_gif_and_slow_motion(work):
    from PIL import Image
    biped_sim("video", "run.npz", "--out", "run.gif", "--no-progress", cwd=work)
    biped_sim("video", "run.npz", "--out", "slow.gif", "--slow", "2", "--no-progress", cwd=work)
    with Image.open(work / "run.gif") as a, Image.open(work / "slow.gif") as b:
        assert a.n_frames == 13 and b.n_frames == 26  # 0.5 s at 25 fps, then at half speed
        assert a.size == (480, 360) and a.info["duration"] == 40


@pytest.mark.skipif(not has("imageio_ffmpeg"), reason="MP4 needs imageio-ffmpeg")
def test_video_mp4(work):
    import imageio.v2 as imageio
    biped_sim("video", "run.npz", "--out", "run.mp4", "--width", "320", "--height", "240", cwd=work)
    reader = imageio.get_reader(str(work / "run.mp4"))
    try:
        assert sum(1 for _ in reader) == 13
        assert reader.get_meta_data()["size"] == (320, 240)
    finally:
        reader.close()


@pytest.mark.slow
def test_picture(work):
    biped_sim("picture", "run.npz", "--out", "gait.png", "--every", "0.25", cwd=work)
    assert (work / "gait.png").stat().st_size > 5_000


@pytest.mark.slow
def test_errors_exit_2_with_a_message(work):
    cases = [
        (("simulate", "--controller", "nosuch", "--seconds", "0.1"), "no controller named 'nosuch'"),
        (("simulate", "--controller", HOLD, "--params", "missing.toml"), "no such parameter file"),
        (("view", "missing.npz", "--snapshot", "x.png"), "no such data file"),
        (("state", "run.npz", "--at", "7", "--out", "s.toml"), "outside the data's time range"),
        (("video", "run.npz", "--out", "run.avi"), "unknown video type"),
        (("simulate", "--controller", "nosuch.zip"), "no such model file"),
    ]
    (work / "broken.npz").write_bytes(b"PK\x03\x04 broken")
    cases.append((("state", "broken.npz", "--at", "0"), "truncated or corrupted"))
    for args, message in cases:
        proc = biped_sim(*args, cwd=work, ok=False)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert message in proc.stderr, (args, proc.stderr)
        assert "Traceback" not in proc.stderr


def test_resuming_from_a_params_file_state_is_refused(work):
    """A state file needs all three fields; a partial parameter file is not one."""
    proc = biped_sim("simulate", "--controller", HOLD, "--initstate", "rest.toml", cwd=work, ok=False)
    assert proc.returncode == 2 and "missing field" in proc.stderr


@pytest.mark.skipif(not has("stable_baselines3"), reason="needs stable-baselines3")
@pytest.mark.slow
def test_simulate_an_sb3_model_with_vecnormalize(work):
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    import biped_env  # noqa: F401  (registers the env)

    folder = work / "sb3"
    folder.mkdir()
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("biped_env/FiveLinkBiped-v0")]))
    venv.obs_rms.mean[:] = np.linspace(-1, 1, 16)
    venv.obs_rms.var[:] = np.linspace(0.5, 2, 16)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0, device="cpu")
    model.save(folder / "model.zip")
    venv.save(str(folder / "vecnormalize.pkl"))
    biped_sim("simulate", "--controller", "sb3/model.zip", "--seconds", "0.05", "--out", "sb3.npz", cwd=work)
    d = load(work / "sb3.npz")
    action, _ = model.predict(venv.normalize_obs(d.state[0]), deterministic=True)
    np.testing.assert_allclose(d.controls[0], 50.0 * np.clip(action, -1, 1), rtol=1e-6)
    assert d.meta["controller"] == "sb3/model.zip" and "vecnormalize.pkl" in d.meta["policy"]


@pytest.mark.skipif(not has("baselines.cr"), reason="needs the clustered-regression controller")
@pytest.mark.slow
def test_teach_and_simulate_the_taught_model(work):
    biped_sim("simulate", "--controller", HOLD, "--params", "rest.toml", "--seconds", "1.5",
              "--out", "teachme.npz", cwd=work)
    proc = biped_sim("teach", "teachme.npz", "--out", "model.npz", cwd=work, ok=False)
    assert proc.returncode == 2 and "not by pd" in proc.stderr  # dagger asks the run's PD
    proc = biped_sim("teach", "teachme.npz", "--out", "model.npz", "--Nop", "3", "--n", "4",
                     "--starti", "1", "--variant", "report", cwd=work)
    assert "model written to model.npz" in proc.stdout
    assert "falls within seconds" in proc.stdout  # the report's recipe says what it does
    biped_sim("simulate", "--controller", "model.npz", "--params", "rest.toml", "--seconds", "0.05",
              "--out", "cr.npz", cwd=work)
    assert len(load(work / "cr.npz")) >= 2
    proc = biped_sim("teach", "teachme.npz", "--out", "m.npz", "--Nop", "500", "--variant", "report",
                     cwd=work, ok=False)
    assert proc.returncode == 2 and "teach:" in proc.stderr


@pytest.mark.skipif(not has("baselines.pd"), reason="needs the PD controller")
@pytest.mark.slow
def test_simulate_pd_by_name(work):
    biped_sim("simulate", "--controller", "pd", "--seconds", "0.1", "--out", "pd.npz", cwd=work)
    d = load(work / "pd.npz")
    assert len(d) == 11 and d.meta["controller"] == "pd"


@pytest.mark.slow
def test_demo_writes_data_gif_and_metrics(work):
    out = work / "demo"
    out.mkdir()
    controller = "pd" if has("baselines.pd") else HOLD
    proc = biped_sim("demo", "--controller", controller, "--seconds", "0.3", "--out-dir", "demo",
                     "--no-progress", cwd=work)
    assert (out / "demo.npz").is_file() and (out / "demo.gif").is_file()
    if has("baselines.metrics"):
        assert "gait metrics:" in proc.stdout and "distance" in proc.stdout
    else:
        assert "gait metrics unavailable" in proc.stdout


@pytest.mark.skipif(not has("baselines.pd"), reason="needs the PD controller")
@pytest.mark.slow
def test_the_policy_names_agree_with_evaluate(work):
    """pd-PRESET in biped-sim, a taught model file in baselines.evaluate: one set of names."""
    biped_sim("simulate", "--controller", "pd-teach", "--seconds", "0.1", "--out", "pdt.npz", cwd=work)
    assert len(load(work / "pdt.npz")) == 11
    proc = biped_sim("simulate", "--controller", "pd-nope", "--seconds", "0.1", cwd=work, ok=False)
    assert proc.returncode == 2 and "unknown PD preset 'nope'" in proc.stderr
    import gymnasium as gym
    from baselines.cr import DEFAULT_MODEL_FILE
    from baselines.evaluate import load_policy
    policy = load_policy(str(DEFAULT_MODEL_FILE), gym.make("biped_env/FiveLinkBiped-v0"))
    assert type(policy).__name__ == "ClusteredRegressionController"


@pytest.mark.slow
def test_simulate_a_varied_world_and_replay_it(work):
    biped_sim("simulate", "--controller", "pd", "--seconds", "0.5", "--terrain", "stairs",
              "--randomize", '{"mass": 0.1, "latency": [0, 1]}', "--pushes",
              '{"interval": [0.2, 0.3], "impulse": [5, 10]}', "--out", "world.npz", cwd=work)
    first = load(work / "world.npz")
    assert set(first.meta["world"]) == {"terrain", "randomization", "pushes"}
    biped_sim("simulate", "--controller", "pd", "--seconds", "0.5", "--world", "world.npz",
              "--out", "again.npz", cwd=work)
    again = load(work / "again.npz")
    np.testing.assert_array_equal(again.state, first.state)
    np.testing.assert_array_equal(again.groundp["ground"], first.groundp["ground"])
    bad = biped_sim("simulate", "--controller", "pd", "--seconds", "0.1", "--terrain", "dunes",
                    "--out", "bad.npz", cwd=work, ok=False)
    assert bad.returncode == 2 and "terrain.family" in bad.stderr
