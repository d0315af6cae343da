"""The per-env infos as views onto one step's columns (training.infos), against the plain
dicts they stand for, alone and through the training script's wrappers."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from training import train as T
from training.infos import EnvInfo, StepColumns, info_column, set_info_column, step_infos


def _columns(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"x_position": rng.normal(size=n), "steps": np.arange(n), "touch": rng.uniform(size=n) > 0.5,
            "forces": rng.normal(size=(n, 4))}


def _dicts(columns: dict[str, np.ndarray], n: int) -> list[dict]:
    """The obvious way: one dict per env, the 1-d columns through tolist()."""
    out = [{} for _ in range(n)]
    for key, col in columns.items():
        values = list(col) if col.ndim > 1 else col.tolist()
        for d, v in zip(out, values):
            d[key] = v
    return out


def _same(a, b) -> None:
    assert list(a) == list(b) and len(a) == len(b)
    for key in b:
        assert type(a[key]) is type(b[key]), key
        np.testing.assert_array_equal(a[key], b[key])


def test_a_view_reads_writes_and_copies_as_the_dict_it_stands_for():
    n = 5
    cols = _columns(n)
    views, dicts = step_infos(cols, n), _dicts(cols, n)
    assert isinstance(views, list) and len(views) == n
    for v, d in zip(views, dicts):
        _same(v, d)
        assert v.get("missing") is None and v.get("missing", 3) == 3 and "missing" not in v
        assert "x_position" in v and v.get("steps") == d["steps"]
        with pytest.raises(KeyError):
            v["missing"]
        for x in (v, d):
            x["terminal_observation"] = np.ones(3)
            x["steps"] = -1                      # a value of its own over the column's
        _same(v, d)
        c = v.copy()
        assert type(c) is dict
        _same(c, d)
        c["new"] = 1                             # a copy is apart from the view
        assert "new" not in v
        for x in (v, d):
            del x["touch"]
            del x["terminal_observation"]
        _same(v, d)
        with pytest.raises(KeyError):
            del v["touch"]
    assert repr(views[0]).startswith("EnvInfo({")
    with pytest.raises(ValueError, match="one entry per env"):
        step_infos({"x": np.zeros(3)}, 4)


def test_set_info_column_adds_a_key_to_views_dicts_and_copies_alike():
    n = 6
    cols = _columns(n)
    values = np.linspace(-1.0, 1.0, n)
    views, dicts = step_infos(cols, n), _dicts(cols, n)
    views[2] = views[2].copy()                   # as VecMonitor replaces an ended env's info
    views[4]["reward_energy"] = 9.0              # a value of its own, which the column replaces
    del views[5]["touch"]                        # a view that left its step's columns
    dicts[4]["reward_energy"] = 9.0
    del dicts[5]["touch"]
    set_info_column(views, "reward_energy", values)
    for d, v in zip(dicts, values):
        d["reward_energy"] = float(v)
    for a, b in zip(views, dicts):
        _same(a, b)
    values[0] = 5.0                              # the column was copied
    assert views[0]["reward_energy"] == -1.0
    assert isinstance(views[0], EnvInfo) and type(views[2]) is dict
    flags = np.array([True, False, True, False, True, False])
    set_info_column(dicts, "clipped", flags)     # plain dicts: written one by one
    assert [d["clipped"] for d in dicts] == flags.tolist() and type(dicts[0]["clipped"]) is bool
    with pytest.raises(ValueError, match="one entry per env"):
        set_info_column(views, "x", np.zeros(n + 1))


@pytest.mark.parametrize("config", ["ppo_clock", "ppo_residual"])
def test_wrapped_native_infos_are_the_dummy_vec_envs(config):
    """The training script's wrappers (gait terms, clock or residual PD, VecMonitor) over the
    native adapter and over a DummyVecEnv of gym.make envs, the same seeds and actions: the
    same observations, rewards and infos (keys, values, types), episodes ending included."""
    cfg = T.load_config("ppo", T.CONFIG_DIR / f"{config}.yaml")
    env_kwargs = T.resolve_backend(cfg["env_kwargs"])
    n, max_steps = 4, 30
    target = cfg.get("forward_speed_target")
    native = T.wrap_envs(cfg, T.make_vec_env(env_kwargs, n, max_steps, "native", forward_speed_target=target))
    dummy = T.wrap_envs(cfg, T.make_vec_env(env_kwargs, n, max_steps, "dummy", forward_speed_target=target))
    native.seed(5)
    dummy.seed(5)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(90):
        actions = rng.uniform(-1.0, 1.0, (n, 4)).astype(np.float32)
        a, b = native.step(actions), dummy.step(actions)
        for x, y in zip(a[:3], b[:3]):
            np.testing.assert_array_equal(x, y, err_msg=f"step {t}")
        for ia, ib in zip(a[3], b[3]):
            assert set(ia) == set(ib), set(ia) ^ set(ib)
            for key in ib:
                if key == "episode":
                    assert ia[key].keys() == ib[key].keys()
                    assert ia[key]["r"] == ib[key]["r"] and ia[key]["l"] == ib[key]["l"]
                    continue
                assert type(ia[key]) is type(ib[key]), key
                np.testing.assert_array_equal(ia[key], ib[key], err_msg=f"step {t} {key}")
        ended += int(np.sum(a[2]))
    assert ended > 0
    native.close()
    dummy.close()


def test_a_released_step_goes_without_the_collector_and_its_views_still_take_writes():
    gc.collect()
    gc.disable()
    try:
        step = StepColumns({"a": np.arange(3.0)}, 3)
        infos = list(step.views)
        step.release()
        set_info_column(infos, "b", np.array([1.0, 2.0, 3.0]))   # one view at a time now
        assert [info["b"] for info in infos] == [1.0, 2.0, 3.0]
        assert infos[1]["a"] == 1.0 and dict(infos[2]) == {"a": 2.0, "b": 3.0}
        np.testing.assert_array_equal(info_column(infos, "b", 0.0), [1.0, 2.0, 3.0])
        del step, infos
        assert gc.collect() == 0        # nothing left in a cycle
        step = StepColumns({"a": np.arange(3.0)}, 3)
        del step
        assert gc.collect() > 0         # not released: the step and its views hold each other
    finally:
        gc.enable()
