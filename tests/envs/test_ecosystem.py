"""The env with other tools: Gymnasium's env matching and RecordVideo, the vector env's
metadata and a construction that fails, the module:id form."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_match import check_environments_match

import biped_env
from biped_env.envs.vector import FiveLinkBipedVectorEnv

ENV_ID = biped_env.ENV_ID


@pytest.mark.slow
def test_backends_give_infos_of_the_same_types_and_values():
    a = gym.make(ENV_ID, backend="compiled")
    b = gym.make(ENV_ID, backend="reference")
    # Gymnasium's check: the same spaces, observations (to its tolerance), terminations and
    # info keys. (Its exact comparison of float scalars cannot hold: the backends agree to
    # rounding, 1e-12, not bit for bit; rewards and info values are compared below instead.)
    check_environments_match(a, b, num_steps=200, seed=0, skip_rew=True, info_comparison="keys-equivalence")
    a.action_space.seed(1)
    for infos in ((a.reset(seed=1)[1], b.reset(seed=1)[1]),):
        assert {k: type(v) for k, v in infos[0].items()} == {k: type(v) for k, v in infos[1].items()}
    for _ in range(200):
        action = a.action_space.sample()
        *ra, ia = a.step(action)
        *rb, ib = b.step(action)
        assert type(ra[1]) is type(rb[1]) and ra[1] == pytest.approx(rb[1], abs=1e-9)
        assert {k: type(v) for k, v in ia.items()} == {k: type(v) for k, v in ib.items()}
        for k in ia:
            np.testing.assert_allclose(np.asarray(ia[k], float), np.asarray(ib[k], float), atol=1e-8, err_msg=k)
        if ra[2] or ra[3]:
            a.reset(seed=2)
            b.reset(seed=2)


def test_vector_env_lists_only_the_render_mode_it_draws():
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    try:
        assert venv.metadata["render_modes"] == ["rgb_array"]
        for mode in venv.metadata["render_modes"]:
            gym.make_vec(ENV_ID, num_envs=1, vectorization_mode="vector_entry_point", render_mode=mode).close()
    finally:
        venv.close()
    assert "human" in gym.make(ENV_ID).unwrapped.metadata["render_modes"]  # the single env's


@pytest.mark.slow
def test_a_failed_construction_closes_quietly():
    with pytest.raises(ValueError, match="compiled kernel only"):
        FiveLinkBipedVectorEnv(num_envs=2, backend="reference")
    half = FiveLinkBipedVectorEnv.__new__(FiveLinkBipedVectorEnv)  # nothing set, as after a raise
    half.close_extras()
    # and in a fresh process, where __del__ runs at exit: no second traceback
    code = ("import gymnasium as gym, biped_env\n"
            "try:\n gym.make_vec('biped_env/FiveLinkBiped-v0', num_envs=2, "
            "vectorization_mode='vector_entry_point', backend='reference')\n"
            "except ValueError:\n pass\nimport gc; gc.collect()\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, \
        proc.stderr


@pytest.mark.slow
def test_module_id_form_imports_the_package():
    code = ("import gymnasium as gym\n"
            "env = gym.make('biped_env:biped_env/FiveLinkBiped-v0')\n"
            "print(env.reset(seed=0)[0].shape)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "(16,)" in proc.stdout, proc.stderr


@pytest.mark.skipif(importlib.util.find_spec("moviepy") is None, reason="needs moviepy (the render extra)")
def test_record_video_writes_an_mp4(tmp_path):
    from gymnasium.wrappers import RecordVideo
    env = RecordVideo(gym.make(ENV_ID, render_mode="rgb_array", max_episode_steps=30), str(tmp_path),
                      episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(np.zeros(4, dtype=np.float32))
        done = terminated or truncated
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000
