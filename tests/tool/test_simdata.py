"""The simulation tool's data: simulate, row alignment, files, bad files, state files, resume."""

from __future__ import annotations

import os
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io

import biped_env
from biped_env.tool.simdata import SimulationData, load, open_loop, simulate
from biped_env.physics.simulator import SimState, Simulator
from biped_env.tool.statefile import read_state, states_equal, write_state

FIELDS = ("state", "controls", "gcstate", "t", "tip_forces")
AT_REST = {"speeds": [0.0] * 7}  # the report's posture, at rest: JointHold keeps it standing


class JointHold:
    """Holds the hip and knee angles of the first observation with a joint PD (a test policy).

    Stands for seconds from the report's posture at rest (double support), falls soon from
    the report's moving initial state. ``from_env`` takes an optional TOML file with ``kp``.
    """

    def __init__(self, kp: float = 200.0, kd=(1.0, 1.0, 0.1, 0.1), max_torque: float = 50.0):
        self.kp, self.kd, self.max_torque = kp, np.asarray(kd), max_torque
        self.ref = None
        self.calls = 0

    @classmethod
    def from_env(cls, env, params_file: str | None = None) -> JointHold:
        kp = 200.0
        if params_file is not None:
            with open(params_file, "rb") as f:
                kp = float(tomllib.load(f)["kp"])
        return cls(kp=kp, max_torque=env.unwrapped.max_torque)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        self.calls += 1
        if self.ref is None or (episode_start is not None and np.any(episode_start)):
            self.ref = obs[3:7].copy()
        m = -self.kp * (obs[3:7] - self.ref) - self.kd * obs[10:14]
        return (m / self.max_torque).astype(np.float32), state


class Constant:
    """A constant normalized action; ``from_env`` reads ``action = [...]`` from an extra TOML."""

    def __init__(self, action=(0.0, 0.0, 0.0, 0.0)):
        self.action = np.asarray(action, dtype=np.float64)

    @classmethod
    def from_env(cls, env, params_file: str | None = None) -> Constant:
        if params_file is None:
            return cls()
        with open(params_file, "rb") as f:
            return cls(tomllib.load(f)["action"])

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.action.copy(), state


def assert_same_data(a: SimulationData, b: SimulationData, same_meta: bool = True) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.st, a.g, a.sim_dt) == (b.st, b.g, b.sim_dt)
    for k in a.robot:
        np.testing.assert_array_equal(a.robot[k], b.robot[k])
    np.testing.assert_array_equal(a.groundp["ground"], b.groundp["ground"])
    assert {k: v for k, v in a.groundp.items() if k != "ground"} == \
        {k: v for k, v in b.groundp.items() if k != "ground"}
    assert a.knees == b.knees
    if same_meta:
        assert a.meta == b.meta


@pytest.fixture(scope="module")
def standing_run() -> SimulationData:
    """5 s of JointHold from the report's posture at rest (the issue's resume check)."""
    return simulate(JointHold(), 5.0, initstate=AT_REST)


@pytest.fixture(scope="module")
def falling_run() -> SimulationData:
    """0.6 s of small constant moments from the report's moving initial state: tips slide and
    lift. The action is float64 with more digits than float32 holds."""
    return simulate(Constant([0.1, -0.123456789012, 0.05, 0.0]), 0.6, terminate_when_unhealthy=False)


# -- simulate -------------------------------------------------------------------------------------
def test_rows_align_initial_state_and_controls(falling_run):
    d = falling_run
    p = biped_env.make_params()
    assert len(d) == 61 and d.state.shape == (61, 16) and d.controls.shape == (61, 4)
    np.testing.assert_array_equal(d.state[0, :7], p.initstate.coordinates)  # row 0: initial state
    np.testing.assert_array_equal(d.state[0, 7:14], p.initstate.speeds)
    np.testing.assert_array_equal(d.gcstate[0], p.initstate.gcstate)
    np.testing.assert_allclose(d.t, 0.01 * np.arange(61), atol=1e-12)
    # state[k + 1] follows from state[k], gcstate[k] and controls[k]
    sim = Simulator(d.params(), d.meta["backend"])
    for k in (0, 17, 59):
        s = sim.step(SimState(d.state[k, :7], d.state[k, 7:14], d.gcstate[k]), d.controls[k])
        np.testing.assert_array_equal(s.coordinates, d.state[k + 1, :7])
        np.testing.assert_array_equal(s.gcstate, d.gcstate[k + 1])
        touch, forces = sim.sensors(s)
        np.testing.assert_array_equal(touch, d.state[k + 1, 14:])
        np.testing.assert_array_equal(forces, d.tip_forces[k + 1])
    assert np.any(d.gcstate[:, [1, 3]] == 1.0) and np.any(d.gcstate[:, [1, 3]] == 0.0)


def test_controls_are_the_applied_moments_in_newton_metres(tmp_path):
    policy = Constant([0.5, -2.0, 0.1, 0.0])  # -2 is clipped to -1 by the env
    d = simulate(policy, 0.05, max_torque=40.0)
    np.testing.assert_array_equal(d.controls, np.tile([20.0, -40.0, 4.0, 0.0], (len(d), 1)))
    assert d.meta["max_torque"] == 40.0


def test_policy_called_once_per_row_the_last_never_applied():
    policy = JointHold()
    d = simulate(policy, 0.1, initstate=AT_REST)
    assert len(d) == 11 and policy.calls == 11


def test_fall_ends_the_run():
    d = simulate(Constant(), 3.0)
    assert d.meta["terminated"] and 2 < len(d) < 301
    assert d.duration < 3.0


def test_noise_only_with_a_seed():
    a = simulate(Constant(), 0.02, seed=3)
    b = simulate(Constant(), 0.02, seed=3)
    c = simulate(Constant(), 0.02)
    assert_same_data(a, b, same_meta=False)  # all but the wall time
    assert not np.array_equal(a.state[0], c.state[0])
    np.testing.assert_array_equal(c.state[0, :7], biped_env.make_params().initstate.coordinates)


def test_initstate_time_starts_the_record(standing_run):
    s = standing_run.state_at(1.0)
    d = simulate(JointHold(), 0.05, initstate=s)
    assert d.t[0] == s["t"]
    np.testing.assert_array_equal(d.state[0, :7], s["coordinates"])
    np.testing.assert_array_equal(d.gcstate[0], s["gcstate"])


def test_bad_policies_and_arguments():
    class Three:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros(3), state

    class NaN:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full(4, np.nan), state

    with pytest.raises(ValueError, match="shape"):
        simulate(Three(), 0.05)
    with pytest.raises(ValueError, match="non-finite"):
        simulate(NaN(), 0.05)
    with pytest.raises(ValueError, match="predict"):
        simulate(object(), 0.05)
    with pytest.raises(ValueError, match="seconds"):
        simulate(Constant(), -1.0)
    with pytest.raises(ValueError, match="robot.m"):
        simulate(Constant(), 0.05, robot={"m": [1.0, -2.0, 1.0]})


def test_zero_seconds_gives_the_initial_row():
    d = simulate(Constant([0.1, 0.0, 0.0, 0.0]), 0.0)
    assert len(d) == 1 and d.controls[0, 0] == 5.0


# -- files ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_files_round_trip_exactly(falling_run, tmp_path, suffix):
    path = falling_run.save(tmp_path / f"run{suffix}")
    assert_same_data(load(path), falling_run)


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_one_row_round_trips(tmp_path, suffix):
    d = simulate(Constant(), 0.0)
    assert_same_data(load(d.save(tmp_path / f"one{suffix}")), d)


def test_mat_has_the_reports_field_names(falling_run, tmp_path):
    path = falling_run.save(tmp_path / "run.mat")
    m = scipy.io.loadmat(path, simplify_cells=True)["data"]
    for name in ("state", "controls", "st", "robot", "groundp", "gcstate", "t"):
        assert name in m
    assert set(m["robot"]) == {"l", "r", "m"}
    assert {"ground", "ky", "by", "kx", "bx", "mus", "muk"} <= set(m["groundp"])
    assert m["state"].shape == (61, 16) and m["groundp"]["ground"].shape[0] == 2


def test_mat_with_only_the_reports_fields_loads(falling_run, tmp_path):
    d = falling_run
    report = {"state": d.state, "controls": d.controls, "st": d.st,
              "robot": {k: v.reshape(-1, 1) for k, v in d.robot.items()},  # columns, as Matlab may
              "groundp": dict(d.groundp)}
    path = tmp_path / "report.mat"
    scipy.io.savemat(path, {"data": report})
    e = load(path)
    np.testing.assert_array_equal(e.state, d.state)
    np.testing.assert_array_equal(e.controls, d.controls)
    np.testing.assert_allclose(e.t, d.t, atol=1e-12)
    assert np.all(np.isnan(e.gcstate))
    with pytest.raises(ValueError, match="gcstate"):
        e.state_at(0.1)


def _corrupt_copies(src: Path, tmp_path: Path) -> dict[str, Path]:
    raw = src.read_bytes()
    out = {"truncated": raw[: len(raw) // 2], "garbage": b"not a data file at all" * 10,
           "empty": b""}
    if src.suffix == ".npz":
        # flip bytes inside the first member's compressed data: the CRC check must catch it
        b = bytearray(raw)
        for i in range(200, 260):
            b[i] ^= 0xFF
        out["flipped"] = bytes(b)
    paths = {}
    for name, content in out.items():
        p = tmp_path / f"{name}{src.suffix}"
        p.write_bytes(content)
        paths[name] = p
    return paths


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_corrupted_files_raise_a_clear_error(falling_run, tmp_path, suffix):
    src = falling_run.save(tmp_path / f"good{suffix}")
    for name, p in _corrupt_copies(src, tmp_path).items():
        with pytest.raises(ValueError, match=r"(truncated or corrupted|bad simulation data|not a simulation)") as e:
            load(p)
        assert str(p) in str(e.value), name


def _rewrite_npz(src: Path, dst: Path, **changes) -> Path:
    with np.load(src) as z:
        fields = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            fields.pop(k)
        else:
            fields[k] = v
    np.savez(dst, **fields)
    return dst


def test_wrong_fields_name_what_is_wrong(falling_run, tmp_path):
    src = falling_run.save(tmp_path / "good.npz")
    T = len(falling_run)
    cases = {
        "missing field.*controls": {"controls": None},
        r"state must have shape \(T, 16\), got shape \(61, 15\)": {"state": falling_run.state[:, :15]},
        r"controls must have shape \(61 x 4\)": {"controls": falling_run.controls[:-1]},
        r"gcstate must have shape \(61 x 4\)": {"gcstate": np.zeros((T, 3))},
        "t has 60 values": {"t": falling_run.t[:-1]},
        "state must be finite": {"state": np.where(np.arange(16) == 3, np.nan, falling_run.state)},
        r"robot.m\[1\] must be positive": {"robot.m": np.array([5.0, -2.0, 1.0])},
        "groundp.ground must have shape": {"groundp.ground": np.zeros(5)},
        "st must be": {"st": np.array([0.01, 0.02])},
        "t must advance by st": {"t": falling_run.t * 2},
        "newer version": {"format_version": np.array(99)},
    }
    for k, (pattern, change) in enumerate(cases.items()):
        bad = _rewrite_npz(src, tmp_path / f"bad{k}.npz", **change)
        with pytest.raises(ValueError, match=pattern):
            load(bad)


def test_other_bad_paths(tmp_path):
    with pytest.raises(ValueError, match="no such data file"):
        load(tmp_path / "missing.npz")
    (tmp_path / "run.csv").write_text("1,2,3")
    with pytest.raises(ValueError, match="unknown data file type"):
        load(tmp_path / "run.csv")
    np.save(tmp_path / "single.npy", np.zeros(3))
    os.replace(tmp_path / "single.npy", tmp_path / "single.npz")
    with pytest.raises(ValueError, match="single array"):
        load(tmp_path / "single.npz")
    scipy.io.savemat(tmp_path / "other.mat", {"x": np.zeros(3)})
    with pytest.raises(ValueError, match="no struct variable 'data'"):
        load(tmp_path / "other.mat")
    d = simulate(Constant(), 0.0)
    with pytest.raises(ValueError, match="unknown data file type"):
        d.save(tmp_path / "run.txt")
    with pytest.raises(ValueError, match="does not exist"):
        d.save(tmp_path / "no" / "such" / "run.npz")


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_failed_write_keeps_the_existing_file(falling_run, tmp_path, monkeypatch, suffix):
    path = falling_run.save(tmp_path / f"run{suffix}")
    before = path.read_bytes()
    other = simulate(Constant([0.2, 0.0, 0.0, 0.0]), 0.05)

    def half_then_fail(f, *args, **kwargs):
        f.write(b"PK\x03\x04 half a file")
        raise OSError("disk full")

    if suffix == ".npz":
        monkeypatch.setattr(np, "savez_compressed", half_then_fail)
    else:
        monkeypatch.setattr(scipy.io, "savemat", half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        other.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left behind
    assert_same_data(load(path), falling_run)


def test_save_replaces_an_existing_file(tmp_path):
    a = simulate(Constant(), 0.02)
    b = simulate(Constant([0.1, 0.0, 0.0, 0.0]), 0.02)
    path = a.save(tmp_path / "run.npz")
    b.save(path)
    assert_same_data(load(path), b)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


def test_npz_holds_no_pickles(falling_run, tmp_path):
    path = falling_run.save(tmp_path / "run.npz")
    with np.load(path, allow_pickle=False) as z:  # would raise on an object array
        assert all(z[k].dtype != object for k in z.files)
    with zipfile.ZipFile(path) as zf:
        assert zf.testzip() is None


def test_simulation_data_checks_its_fields(falling_run):
    kw = falling_run.as_dict()
    with pytest.raises(ValueError, match="tip_forces has 60 rows but state has 61"):
        SimulationData(**{**kw, "tip_forces": kw["tip_forces"][:-1]})
    with pytest.raises(ValueError, match="robot must be a dict"):
        SimulationData(**{**kw, "robot": {"l": [1, 1, 1]}})
    with pytest.raises(ValueError, match="outside the data's time range"):
        falling_run.state_at(5.0)


# -- state files ----------------------------------------------------------------------------------
def test_state_file_round_trips_bit_exactly(falling_run, tmp_path):
    s = falling_run.state_at(0.37)
    assert s["t"] == falling_run.t[37]
    path = write_state(tmp_path / "s.toml", s, source="run.npz")
    back = read_state(path)
    assert states_equal(back, s)
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    assert doc["source"] == "run.npz" and set(doc["initstate"]) == {"coordinates", "speeds", "gcstate"}


def test_bad_state_files(tmp_path):
    good = "t = 1.0\n[initstate]\ncoordinates = [0,1.3,0,0,0,0.2,0.2]\nspeeds = [0,0,0,0,0,0,0]\ngcstate = [0,1,0,1]\n"
    cases = {
        "not a valid TOML": "t = = 1",
        r"no \[initstate\] table": "t = 1.0\n",
        r"coordinates must have shape \(7,\)": good.replace("0.2,0.2]", "0.2]"),
        "unknown entries": "speed = 3\n" + good,
        r"unknown field\(s\) \['q'\]": good + "q = [1]\n",
        "sliding flag": good.replace("gcstate = [0,1,0,1]", "gcstate = [0,0.5,0,1]"),
        "t must be a number": good.replace("t = 1.0", 't = "one"'),
        "missing field": good.replace("speeds = [0,0,0,0,0,0,0]\n", ""),
    }
    for k, (pattern, text) in enumerate(cases.items()):
        p = tmp_path / f"bad{k}.toml"
        p.write_text(text)
        with pytest.raises(ValueError, match=pattern):
            read_state(p)
    with pytest.raises(ValueError, match="cannot read"):
        read_state(tmp_path / "missing.toml")
    p = tmp_path / "good.toml"
    p.write_text(good)
    assert read_state(p)["t"] == 1.0


# -- the resume check -----------------------------------------------------------------------------
def test_resume_check(standing_run, tmp_path):
    """Simulate 5 s; save the state at 2.5 s; start from it and replay the recorded controls of
    2.5 s to 3.5 s: the result equals the original to 1e-9."""
    d = standing_run
    assert len(d) == 501 and not d.meta["terminated"]
    path = write_state(tmp_path / "state.toml", d.state_at(2.5))
    resumed = d.replay(2.5, 3.5, initstate=read_state(path))
    assert len(resumed) == 101
    np.testing.assert_allclose(resumed.t, d.t[250:351], rtol=0, atol=1e-12)
    np.testing.assert_allclose(resumed.state, d.state[250:351], rtol=0, atol=1e-9)
    np.testing.assert_allclose(resumed.gcstate, d.gcstate[250:351], rtol=0, atol=1e-9)
    np.testing.assert_allclose(resumed.tip_forces, d.tip_forces[250:351], rtol=0, atol=1e-6)


def test_resume_check_through_slips_and_lift_off(falling_run, tmp_path):
    d = falling_run
    k = 20
    assert np.any(np.diff(d.gcstate[k:51, [0, 2]], axis=0) != 0)  # anchors move in the window
    path = write_state(tmp_path / "state.toml", d.state_at(d.t[k]))
    resumed = d.replay(d.t[k], d.t[50], initstate=read_state(path))
    np.testing.assert_allclose(resumed.state, d.state[k:51], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(resumed.gcstate[:, [1, 3]], d.gcstate[k:51, [1, 3]])


def test_resume_of_a_file_round_trip(standing_run, tmp_path):
    """The same through the saved data file: the data file holds all the model needs."""
    d = load(standing_run.save(tmp_path / "run.mat"))
    resumed = d.replay(2.5, 3.0)
    np.testing.assert_allclose(resumed.state, standing_run.state[250:301], rtol=0, atol=1e-9)


def test_a_controlled_resume_differs_only_by_the_controllers_memory(standing_run):
    """Resuming a controlled run starts the controller afresh: JointHold then holds the
    angles of the resumed state, which the original run's memory did not."""
    d = standing_run
    s = d.state_at(2.5)
    again = simulate(JointHold(), 0.5, initstate=s)
    np.testing.assert_array_equal(again.state[0], d.state[250])
    assert again.t[0] == d.t[250]


def test_open_loop_checks_its_arguments():
    with pytest.raises(ValueError, match="controls must have shape"):
        open_loop(np.zeros(4))
    with pytest.raises(ValueError, match="unknown argument"):
        open_loop(np.zeros((2, 4)), max_torque=3.0)
    d = open_loop(np.zeros((3, 4)))
    assert len(d) == 4 and d.t[0] == 0.0


def test_meta_is_stored_as_json(tmp_path):
    d = simulate(Constant(), 0.0, seed=np.int64(4))
    assert load(d.save(tmp_path / "a.npz")).meta["seed"] == 4
    d.meta["bad"] = object()
    with pytest.raises(ValueError, match="JSON-serializable"):
        d.save(tmp_path / "b.npz")
    assert not (tmp_path / "b.npz").exists()


def test_package_exports_the_tool():
    import biped_env.tool.simdata as simdata
    assert biped_env.simulate is simdata.simulate and biped_env.load is simdata.load
    assert biped_env.SimulationData is simdata.SimulationData


@pytest.mark.skipif("compiled" not in Simulator.BACKENDS, reason="no compiled backend")
def test_resume_check_on_the_compiled_backend(tmp_path):
    d = simulate(JointHold(), 3.0, initstate=AT_REST, backend="compiled")
    assert d.meta["backend"] == "compiled"
    path = write_state(tmp_path / "state.toml", d.state_at(1.5))
    resumed = load(d.save(tmp_path / "run.npz")).replay(1.5, 2.5, initstate=read_state(path))
    assert resumed.meta["backend"] == "compiled"
    np.testing.assert_allclose(resumed.state, d.state[150:251], rtol=0, atol=1e-9)
