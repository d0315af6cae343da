"""The one policy loader (biped_env.tool.policies): every kind of name through the entry of
each tool that takes one (biped-sim --controller, baselines.evaluate --policy,
training.compare --policy), and its one rule for the VecNormalize statistics."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

import gymnasium as gym  # noqa: E402
import yaml  # noqa: E402

import biped_env  # noqa: E402,F401  (registers the env)
from baselines import evaluate  # noqa: E402
from baselines.cr import DEFAULT_MODEL_FILE, ClusteredRegressionController, load_model, save_model  # noqa: E402
from baselines.pd import PDController  # noqa: E402
from biped_env.tool import cli, policies  # noqa: E402
from biped_env.tool.policies import ResidualPolicy, SB3Policy, load_policy, vecnormalize_path  # noqa: E402
from training import compare  # noqa: E402
from training import train as T  # noqa: E402


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> dict[str, Path]:
    """A PPO model trained 64 steps under VecNormalize, saved as a plain zip with
    vecnormalize.pkl beside it, as a training run (config.yaml, best model, a checkpoint)
    and as a residual run; and the shipped CR model as .npz and .mat."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    d = tmp_path_factory.mktemp("policies")
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("biped_env/FiveLinkBiped-v0", max_episode_steps=50)]))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    out = {}
    (d / "plain").mkdir()
    model.save(d / "plain" / "model.zip")
    venv.save(str(d / "plain" / "vecnormalize.pkl"))
    out["plain"] = d / "plain" / "model.zip"
    for name, residual in (("run", None), ("residual", {"policy": "pd", "scale": 0.2, "preset": None})):
        run = d / name
        (run / "checkpoints").mkdir(parents=True)
        (run / "config.yaml").write_text(yaml.safe_dump(
            {"algo": "ppo", "env_kwargs": {"backend": "compiled"}, "normalize": {"norm_obs": True},
             "residual": residual}))
        model.save(run / "best_model.zip")
        venv.save(str(run / "best_model_vecnormalize.pkl"))
        model.save(run / "checkpoints" / "model_64_steps.zip")
        venv.save(str(run / "checkpoints" / "model_vecnormalize_64_steps.pkl"))
        out[name] = run / "best_model.zip"
        out[f"{name}_checkpoint"] = run / "checkpoints" / "model_64_steps.zip"
    save_model(d / "cr.mat", *load_model(DEFAULT_MODEL_FILE))
    out["npz"], out["mat"] = DEFAULT_MODEL_FILE, d / "cr.mat"
    out["model"], out["venv"] = model, venv
    return out


@pytest.fixture(scope="module")
def env():
    e = evaluate.make_env(0.2)
    yield e
    e.close()


#: The three tools' entries: each takes a name and the env, and returns the policy.
TOOLS = {
    "biped-sim": cli.load_controller,
    "baselines.evaluate": evaluate.load_policy,
    "training.compare": compare.load_policy,
}


def test_the_three_tools_call_the_one_loader():
    assert evaluate.load_policy is load_policy and compare.load_policy is load_policy
    # biped-sim's entry wraps it only to turn a ValueError into its usage error


def _names(models) -> dict[str, tuple[str, type]]:
    return {"pd": ("pd", PDController), "pd-teach": ("pd-teach", PDController),
            "cr": ("cr", ClusteredRegressionController),
            "model.npz": (str(models["npz"]), ClusteredRegressionController),
            "model.mat": (str(models["mat"]), ClusteredRegressionController),
            "module:Class": ("baselines.pd:PDController", PDController),
            "sb3 zip": (str(models["plain"]), SB3Policy),
            "run zip": (str(models["run"]), SB3Policy),
            "checkpoint zip": (str(models["run_checkpoint"]), SB3Policy),
            "residual run zip": (str(models["residual"]), ResidualPolicy)}


@pytest.mark.parametrize("tool", sorted(TOOLS))
def test_every_kind_of_name_loads_through_every_tool(tool, models, env):
    load = TOOLS[tool]
    obs, _ = env.reset(seed=0)
    for kind, (spec, cls) in _names(models).items():
        policy = load(spec, env)
        assert isinstance(policy, cls), (tool, kind, type(policy))
        action, _ = policy.predict(obs, None, np.array([True]), True)
        assert np.shape(action) == (4,) and np.all(np.abs(action) <= 1.0 + 1e-6), (tool, kind)
    pd_teach = load("pd-teach", env)
    assert pd_teach.params.cycle == PDController(preset="teach").params.cycle


def test_an_sb3_policy_normalizes_with_its_statistics(models, env):
    obs, _ = env.reset(seed=1)
    model, venv = models["model"], models["venv"]
    want, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    for key in ("plain", "run", "run_checkpoint"):
        policy = load_policy(str(models[key]), env)
        assert policy.obs_normalizer is not None and policy.exclude_x0 is False
        np.testing.assert_array_equal(policy.predict(obs)[0], want)
    assert "vecnormalize.pkl" in load_policy(str(models["plain"])).description
    assert T.load_policy(models["run"]).name == "ppo:best_model.zip"


def test_a_residual_run_adds_pd_under_the_model(models, env):
    policy = load_policy(str(models["residual"]), env)
    assert policy.scale == 0.2 and isinstance(policy.base, PDController)
    assert isinstance(T.load_policy(models["residual"]), ResidualPolicy)
    obs, _ = env.reset(seed=2)
    pd_action, _ = PDController.from_env(env).predict(obs, None, np.array([True]))
    learned, _ = load_policy(str(models["run"]), env).predict(obs)
    want = np.clip(pd_action + 0.2 * np.asarray(learned, dtype=np.float64), -1, 1).astype(np.float32)
    np.testing.assert_array_equal(policy.predict(obs, None, np.array([True]))[0], want)


def test_one_vecnormalize_rule(tmp_path):
    zip_ = tmp_path / "best_model.zip"
    zip_.touch()
    assert vecnormalize_path(zip_) is None
    for name in ("best_model.pkl", "vecnormalize.pkl", "best_model_vecnormalize.pkl"):
        (tmp_path / name).touch()
        assert vecnormalize_path(zip_).name == name  # the more specific file wins
    ckpt = tmp_path / "model_1000_steps.zip"
    (tmp_path / "model_vecnormalize_1000_steps.pkl").touch()
    assert vecnormalize_path(ckpt).name == "model_vecnormalize_1000_steps.pkl"


def test_a_run_that_normalizes_needs_its_statistics(models, tmp_path, env):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("algo: ppo\nnormalize: {norm_obs: true}\n")
    models["model"].save(run / "final_model.zip")
    for load in TOOLS.values():
        with pytest.raises(Exception, match="uses VecNormalize but no statistics"):
            load(str(run / "final_model.zip"), env)
    with open(run / "final_model.pkl", "wb") as fh:
        pickle.dump({"not": "statistics"}, fh)
    with pytest.raises(ValueError, match="not VecNormalize statistics"):
        load_policy(str(run / "final_model.zip"), env)
    (run / "config.yaml").write_text("algo: a2c\n")
    with pytest.raises(ValueError, match="algo must be one of"):
        load_policy(str(run / "final_model.zip"), env)


@pytest.mark.parametrize("spec, message", [
    ("nosuch", "no controller named 'nosuch'"),
    ("missing/model.zip", "no such model file"),
    ("missing/model.npz", "no such model file"),
    ("pd-nope", "unknown PD preset 'nope'"),
    ("baselines.pd:Nope", "cannot be imported"),
])
def test_the_same_errors_from_every_tool(spec, message, env):
    for load in TOOLS.values():
        with pytest.raises((ValueError, cli.CommandError), match=message):
            load(spec, env)


def test_without_an_env_the_controllers_take_their_defaults():
    assert isinstance(load_policy("pd"), PDController)
    assert load_policy("pd-teach").params.cycle == PDController(preset="teach").params.cycle
    assert isinstance(load_policy("cr"), ClusteredRegressionController)


def test_the_tools_run_a_model_end_to_end(models, tmp_path, capsys):
    """biped-sim simulate, baselines.evaluate and training.compare on the same zip."""
    spec = str(models["residual"])
    assert cli.main(["simulate", "--controller", spec, "--seconds", "0.1", "--no-progress",
                     "--out", str(tmp_path / "run.npz")]) == 0
    data = biped_env.load(tmp_path / "run.npz")
    assert len(data) == 11 and data.meta["policy"].startswith("residual-pd:ppo:best_model.zip")
    assert evaluate.main(["--policy", spec, "--policy", "pd-teach", "--seconds", "0.1", "--episodes", "1"]) == 0
    assert "pd-teach" in capsys.readouterr().out
    out = compare.compare([("residual", spec), ("cr", str(models["mat"]))], episodes=1, seconds=0.1)
    assert set(out["results"]) == {"residual", "cr"}
    assert policies.run_env_kwargs(spec) == {}


def _spy(monkeypatch, owner, name: str) -> list[dict]:
    """Replace ``owner.name`` (for this test) by a wrapper that records each call's keyword
    arguments in the returned list and then calls the original."""
    calls: list[dict] = []
    original = getattr(owner, name)

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, spy)
    return calls


def test_a_run_that_observes_the_height_above_ground_keeps_it_everywhere(models, tmp_path,
                                                                          monkeypatch):
    """A run whose config has ``height_above_ground``: its policy says so (also under a
    residual), and the suite and the comparison make their envs with it; a controller has
    none."""
    from baselines import suite as S
    from biped_env.tool.policies import policy_env_kwargs

    run = tmp_path / "above"
    run.mkdir()
    for name, residual in (("plain", None), ("residual", {"policy": "pd", "scale": 0.2})):
        (run / "config.yaml").write_text(yaml.safe_dump(
            {"algo": "ppo", "env_kwargs": {"backend": "compiled", "height_above_ground": True},
             "normalize": {"norm_obs": True}, "residual": residual}))
        models["model"].save(run / f"{name}.zip")
        models["venv"].save(str(run / f"{name}_vecnormalize.pkl"))
        policy = load_policy(str(run / f"{name}.zip"))
        assert policy_env_kwargs(policy) == {"height_above_ground": True}, name
        assert policies.run_env_kwargs(run / f"{name}.zip") == {"height_above_ground": True}
    assert policy_env_kwargs(load_policy("pd")) == {}
    made = _spy(monkeypatch, gym, "make_vec")
    S.run_scenario(policy, {"terrain": {"family": "slope", "degrees": -3.0}}, 2, seconds=0.1)
    assert made[0]["height_above_ground"] is True and made[0]["terrain"]["degrees"] == -3.0
    envs = _spy(monkeypatch, evaluate, "make_env")
    out = compare.compare([("learned", str(run / "plain.zip")), ("pd", "pd")], episodes=1,
                          seconds=0.1)
    assert set(out["results"]) == {"learned", "pd"}
    assert [kw.get("height_above_ground") for kw in envs] == [None, True]
