"""Bad inputs and damaged files: each case a clear ValueError (or biped-sim's exit 2), fast.

The bound on the work of a step (biped_env.physics.params), the ground builders' bounds, the
checks of states, settings, seeds and loaded files, the atomic writes (biped_env.util.atomic),
the capped npz reader (biped_env.util.npz), and pickling an env that has rendered.
"""

from __future__ import annotations

import copy
import io
import os
import pickle
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import biped_env  # noqa: F401  (registers the env)
from biped_env import grounds
from biped_env.util.atomic import atomic_path, atomic_write, atomic_write_text, clean_stale_parts
from biped_env.util.npz import MAX_BYTES, read_npz
from biped_env.envs.env import FiveLinkBipedEnv
from biped_env.physics.params import MAX_SUBSTEPS, make_params
from biped_env.tool.simdata import load, open_loop

TESTS = Path(__file__).parent


def quick(fn, match: str, seconds: float = 1.0) -> None:
    """``fn()`` raises ValueError matching ``match`` within ``seconds``."""
    t = time.perf_counter()
    with pytest.raises(ValueError, match=match):
        fn()
    assert time.perf_counter() - t < seconds


# -- 1. the work of a step is bounded ----------------------------------------------------------
def test_substeps_per_step_are_bounded():
    quick(lambda: make_params(st=1e4, sim_dt=1e-5), r"st / sim_dt.*at most 100000")
    quick(lambda: make_params(sim_dt=1e-12), r"sim_dt must be at least 1e-09")
    quick(lambda: make_params(st=316.0), r"st / sim_dt.*at most 100000")
    p = make_params(st=1.0, sim_dt=1e-5)  # the bound itself is allowed
    assert p.substeps == MAX_SUBSTEPS


def test_overflows_in_parameter_checks_are_value_errors():
    quick(lambda: make_params(sim_dt=5e-324), "sim_dt")
    quick(lambda: make_params(st=10**400), "st must be finite")
    quick(lambda: make_params(g=-(10**400)), "g must be finite")
    quick(lambda: make_params(robot={"m": [10**400, 1, 1]}), "robot.m")
    quick(lambda: make_params(knees={"kk": 10**309}), "knees.kk")
    quick(lambda: grounds.rough(amplitude=float("nan")), "amplitude")
    quick(lambda: grounds.rough(amplitude=1e308), "amplitude")
    quick(lambda: grounds.flat(height=10**400), "height")


def test_ground_builders_count_their_points_first():
    quick(lambda: grounds.steps(length=1e-5, ramp=1e-6), r"length.*at most 1000000")
    quick(lambda: grounds.flat(dx=1e-9), r"dx.*at most 1000000")
    quick(lambda: grounds.slope(2.0, dx=1e-9), r"dx.*at most 1000000")
    quick(lambda: grounds.rough(dx=1e-9), r"dx.*at most 1000000")
    quick(lambda: grounds.steps(dx=1e-9), r"dx.*at most 1000000")
    quick(lambda: make_params(groundp={"ground": {"builder": "steps", "length": 1e-5, "ramp": 1e-6}}),
          "length")
    quick(lambda: grounds.slope(90.0), r"degrees must lie in \(-90, 90\)")
    quick(lambda: grounds.steps(height=100.0, length=10.0, dx=1.0, x_stop=2e5), "climb beyond")
    quick(lambda: grounds.rough(seed=-1), "seed")


def test_ground_span_and_size_are_bounded():
    quick(lambda: make_params(groundp={"ground": [[-1e308, 1e308], [0.0, 0.0]]}), r"within \+-1e\+06")
    quick(lambda: make_params(groundp={"ground": [[0.0, 1.0], [0.0, 1e7]]}), r"within \+-1e\+06")
    quick(lambda: make_params(groundp={"ground": np.zeros((2, 1_000_001))}), "at most 1000000")


def test_builders_are_unchanged_for_valid_arguments():
    # the defaults' point counts and sums, as before the bounds
    assert grounds.flat().shape == (2, 10051)
    assert grounds.steps().shape == (2, 11050)
    np.testing.assert_allclose(grounds.steps()[1][-1], 0.02 * 999, rtol=1e-12)
    assert grounds.rough().shape == (2, 10051)


# -- 4. validation ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def env():
    e = FiveLinkBipedEnv(backend="reference")
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("change, match", [
    ({"gcstate": [0.0, 0.5, 0.0, 1.0]}, r"gcstate\[1\] \(a sliding flag\) must be 0 or 1"),
    ({"gcstate": [0.0, 1.0, 0.0, 7.0]}, r"gcstate\[3\] \(a sliding flag\) must be 0 or 1"),
    ({"velocity": [0.0] * 7}, "unknown field"),
    ({"t": None}, "state.t must be a number"),
    ({"coordinates": None}, "state.coordinates must be 7 finite numbers"),
    ({"speeds": [None] * 7}, "state.speeds must be 7 finite numbers"),
    ({"gcstate": [True, False, True, False]}, "state.gcstate must be 4 finite numbers"),
    ({"t": float("inf")}, "state.t must be finite"),
    ({"coordinates": ["a"] * 7}, "state.coordinates must be 7 finite numbers"),
])
def test_set_state_rules(env, change, match):
    before = env.get_state()
    with pytest.raises(ValueError, match=match):
        env.set_state({**before, **change})
    after = env.get_state()
    assert all(np.array_equal(before[k], after[k]) for k in before)


@pytest.mark.parametrize("kwargs, match", [
    ({"ctrl_cost_weight": -1e308}, r"ctrl_cost_weight must lie within \+-1e\+09"),
    ({"forward_reward_weight": float("inf")}, "must be finite"),
    ({"healthy_reward": 10**400}, "healthy_reward must be a finite number"),
    ({"max_torque": "50"}, "max_torque must be a number"),
    ({"reset_noise_scale": 1e308}, "reset_noise_scale must lie within"),
    ({"reset_noise_scale": 1e4}, "reset_noise_scale must be at most 1000"),
    ({"terminate_when_unhealthy": "no"}, "terminate_when_unhealthy must be True or False"),
    ({"terminate_when_unhealthy": 0}, "terminate_when_unhealthy must be True or False"),
    ({"exclude_current_positions_from_observation": None}, "must be True or False"),
    ({"width": None}, "width must be a whole number of pixels"),
    ({"height": 100.5}, "height must be a whole number of pixels"),
    ({"width": 10**6}, "width must be a whole number of pixels from 16 to 8192"),
    ({"healthy_z_range": (0.9, float("nan"))}, "healthy_z_range"),
    ({"healthy_angle_range": "ab"}, "healthy_angle_range"),
])
def test_env_settings_rules(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FiveLinkBipedEnv(backend="reference", **kwargs)


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_reset_seed_rules(env, seed):
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)


@pytest.mark.parametrize("seed", [-1, 1.5, True, [0, -1], [0, 1.5], [0], "ab"])
def test_vector_reset_seed_rules(seed):
    v = gym.make_vec("biped_env/FiveLinkBiped-v0", num_envs=2, vectorization_mode="vector_entry_point")
    try:
        with pytest.raises(ValueError, match="seed"):
            v.reset(seed=seed)
        obs, _ = v.reset(seed=[3, None])
        assert np.all(np.isfinite(obs))
    finally:
        v.close()


def _data(tmp_path: Path) -> Path:
    d = open_loop(np.zeros((3, 4)))
    path = tmp_path / "run.npz"
    d.save(path)
    return path


def _rewrite_npz(src: Path, dst: Path, **changes) -> Path:
    fields = read_npz(src)
    fields.update(changes)
    np.savez_compressed(dst, **fields)
    return dst


@pytest.mark.parametrize("changes, match", [
    ({"gcstate": np.array([[0, 0.5, 0, 1]] * 4, float)}, r"gcstate\[0, 1\] \(a sliding flag\) must be 0 or 1"),
    ({"tip_forces": np.full((4, 4), np.inf)}, "tip_forces must be finite, or NaN"),
    ({"format_version": np.array(99)}, "newer version of the tool"),
    ({"format_version": np.array(0)}, "unknown format_version 0"),
    ({"format_version": np.array(1.5)}, "format_version must be a whole number"),
    ({"format_version": np.array("one")}, "format_version must be a whole number"),
    ({"groundp.ground": np.array([[-1e308, 1e308], [0.0, 0.0]])}, r"within \+-1e\+06"),
])
def test_load_rules(tmp_path, changes, match):
    bad = _rewrite_npz(_data(tmp_path), tmp_path / "bad.npz", **changes)
    with pytest.raises(ValueError, match=match) as info:
        load(bad)
    assert "bad.npz" in str(info.value)


def test_load_rules_of_mat_files(tmp_path):
    import scipy.io
    path = tmp_path / "run.mat"
    open_loop(np.zeros((3, 4))).save(path)
    mat = scipy.io.loadmat(path, simplify_cells=True)
    mat["data"]["format_version"] = 7.0
    scipy.io.savemat(tmp_path / "new.mat", {"data": mat["data"]})
    with pytest.raises(ValueError, match="newer version"):
        load(tmp_path / "new.mat")
    mat["data"]["format_version"] = 1.0
    mat["data"]["gcstate"][2, 3] = 0.5
    scipy.io.savemat(tmp_path / "flag.mat", {"data": mat["data"]})
    with pytest.raises(ValueError, match="sliding flag"):
        load(tmp_path / "flag.mat")


def _patch_declared_sizes(path: Path, size: int) -> None:
    """Make every member of a zip declare ``size`` uncompressed bytes (local and central
    headers), as a zip bomb's honest headers would."""
    raw = bytearray(path.read_bytes())
    i = 0
    while (i := raw.find(b"PK\x03\x04", i)) >= 0:
        struct.pack_into("<I", raw, i + 22, size)
        i += 4
    i = 0
    while (i := raw.find(b"PK\x01\x02", i)) >= 0:
        struct.pack_into("<I", raw, i + 24, size)
        i += 4
    path.write_bytes(bytes(raw))


def test_npz_sizes_are_capped_before_reading(tmp_path):
    path = _data(tmp_path)
    _patch_declared_sizes(path, 2**32 - 1)
    t = time.perf_counter()
    with pytest.raises(ValueError, match=f"at most {MAX_BYTES} are read"):
        load(path)
    assert time.perf_counter() - t < 0.5
    # a header declaring a huge array in a small member
    huge = tmp_path / "huge.npz"
    with zipfile.ZipFile(huge, "w") as z:
        hdr = io.BytesIO()
        np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False,
                                                   "shape": (10**12, 16)})
        z.writestr("state.npy", hdr.getvalue() + b"\0" * 64)
    with pytest.raises(ValueError, match="header declares an array of 128000000000000 bytes"):
        load(huge)
    # object arrays (a pickle) are never read
    obj = tmp_path / "obj.npz"
    np.savez(obj, state=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="dtype object"):
        read_npz(obj)


def test_npz_member_that_inflates_past_its_declared_size_is_rejected(tmp_path):
    path = tmp_path / "lying.npz"
    np.savez_compressed(path, state=np.zeros((4096, 16)))
    _patch_declared_sizes(path, 200)  # claims 200 bytes, holds 512 KiB
    with pytest.raises(ValueError, match="not a readable .npz"):
        load(path)


@pytest.mark.slow
def test_a_2_gib_zip_bomb_is_rejected_before_it_is_inflated(tmp_path):
    bomb = tmp_path / "bomb.npz"
    hdr = io.BytesIO()
    np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False,
                                               "shape": (2**28,)})
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("state.npy", "w", force_zip64=True) as f:
            f.write(hdr.getvalue())
            chunk = bytes(2**24)
            for _ in range(2**31 // 2**24):
                f.write(chunk)
    assert bomb.stat().st_size < 4 * 2**20
    t = time.perf_counter()
    with pytest.raises(ValueError, match="declare 2147483"):
        load(bomb)
    assert time.perf_counter() - t < 0.5


def test_mat_sizes_are_capped_before_scipy_reads(tmp_path):
    import scipy.io
    from biped_env.util.npz import check_mat
    path = tmp_path / "run.mat"
    open_loop(np.zeros((3, 4))).save(path)
    raw = bytearray(path.read_bytes())
    # an uncompressed element declaring 4 GiB after the header
    big = tmp_path / "big.mat"
    big.write_bytes(bytes(raw[:128]) + struct.pack("<II", 14, 2**32 - 8) + bytes(64))
    with pytest.raises(ValueError, match=r"not a readable .mat file \(truncated or corrupted\?\): "
                                         r"an element of 4294967288 bytes runs past"):
        load(big)
    # a damaged compressed element: refused before scipy parses what it inflates to
    cut = tmp_path / "cut.mat"
    cut.write_bytes(bytes(raw[:300]) + bytes(reversed(raw[300:340])) + bytes(raw[340:]))
    with pytest.raises(ValueError, match="compressed element is damaged"):
        load(cut)
    # an uncompressed matrix whose data does not match its dimensions
    plain = tmp_path / "plain.mat"
    scipy.io.savemat(plain, {"data": np.arange(6.0).reshape(2, 3)})
    check_mat(plain)
    wrong = bytearray(plain.read_bytes())
    i = wrong.index(struct.pack("<II", 5, 8)) + 8    # the dimensions: 2 x 3 -> 2 x 4
    struct.pack_into("<i", wrong, i + 4, 4)
    plain.write_bytes(bytes(wrong))
    with pytest.raises(ValueError, match=r"array data of 48 bytes for dimensions \[2, 4\]"):
        check_mat(plain)
    # a compressed element inflating past the cap: refused while inflating, in a stream
    bomb = tmp_path / "bomb.mat"
    scipy.io.savemat(bomb, {"data": {"state": np.zeros((2**16, 16))}}, do_compression=True)
    assert bomb.stat().st_size < 2**16
    with pytest.raises(ValueError, match="inflate to more than 1000000 bytes"):
        check_mat(bomb, max_bytes=10**6)
    check_mat(bomb)  # 8 MiB: within the default cap
    from baselines.cr import load_model
    with pytest.raises(ValueError, match="big.mat: not a readable .mat file"):
        load_model(big)
    # a sparse matrix beside the data reads; one whose indices are wrong is refused
    import scipy.sparse
    mat = scipy.io.loadmat(path)
    both = tmp_path / "both.mat"
    scipy.io.savemat(both, {"data": mat["data"], "S": scipy.sparse.eye(3, format="csc")})
    assert len(load(both)) == 4
    raw = bytearray(both.read_bytes())
    i = raw.rindex(struct.pack("<IIiiii", 5, 16, 0, 1, 2, 3))  # the column starts
    struct.pack_into("<i", raw, i + 12, 9)
    both.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="sparse matrix's indices"):
        load(both)


# -- 3. atomic writes, damaged files -----------------------------------------------------------
def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    path = tmp_path / "out.json"
    atomic_write_text(path, '{"old": 1}')

    def half(f):
        f.write(b'{"new": ')
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, half)
    assert path.read_text() == '{"old": 1}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("partial")
            raise RuntimeError
    assert path.read_text() == '{"old": 1}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_atomic_write_keeps_permissions_and_cleans_stale_parts(tmp_path):
    path = tmp_path / "model.npz"
    path.write_bytes(b"old")
    os.chmod(path, 0o600)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".model.npz.{dead}-0123abcd.part.npz"
    old_style = tmp_path / ".model.npz.89abcdef.part"
    mine = tmp_path / f".model.npz.{os.getpid()}-0badf00d.part.npz"
    other = tmp_path / ".other.npz.0123abcd.part"
    for p in (stale, old_style, mine, other):
        p.write_bytes(b"x")
    past = time.time() - 7200
    os.utime(old_style, (past, past))
    atomic_write(path, lambda f: f.write(b"new"))
    assert path.read_bytes() == b"new"
    assert (path.stat().st_mode & 0o777) == 0o600
    left = {p.name for p in tmp_path.iterdir()}
    assert left == {"model.npz", mine.name, other.name}
    assert clean_stale_parts(path) == []


def test_atomic_write_errors_are_clear(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        atomic_write_text(tmp_path / "no" / "such.json", "{}")
    with pytest.raises(ValueError, match="is a folder"):
        atomic_write_text(tmp_path, "{}")


@pytest.fixture(scope="module")
def model_file(tmp_path_factory) -> Path:
    from baselines.cr import DEFAULT_MODEL_FILE
    return Path(DEFAULT_MODEL_FILE)


def _damaged(model_file: Path, folder: Path) -> dict[str, Path]:
    raw = model_file.read_bytes()
    out = {"empty": b"", "truncated": raw[: len(raw) // 2], "garbage": os.urandom(4096),
           "bitflip": raw[:2000] + bytes([raw[2000] ^ 0xFF]) + raw[2001:]}
    paths = {}
    for name, data in out.items():
        paths[name] = folder / f"{name}.npz"
        paths[name].write_bytes(data)
    return paths


def test_damaged_models_raise_value_errors_naming_the_file(model_file, tmp_path):
    from baselines.cr import load_model
    for name, path in _damaged(model_file, tmp_path).items():
        with pytest.raises(ValueError, match=f"{name}.npz: not a readable .npz model file"):
            load_model(path)


def test_save_model_keeps_the_previous_model_when_the_save_fails(model_file, tmp_path, monkeypatch):
    from baselines import cr
    path = tmp_path / "taught.npz"
    model, dp = cr.load_model(model_file)
    cr.save_model(path, model, dp)
    before = path.read_bytes()

    def failing_savez(fh, **arrays):
        fh.write(b"PK\x03\x04 half a model")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", failing_savez)  # what cr.save_model calls
    with pytest.raises(OSError, match="No space left"):
        cr.save_model(path, model, dp)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["taught.npz"]


def _biped_sim(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "biped_env.tool.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_biped_sim_exits_2_on_damaged_model_and_data_files(model_file, tmp_path):
    paths = _damaged(model_file, tmp_path)
    for name in ("empty", "truncated"):
        proc = _biped_sim("simulate", "--controller", str(paths[name]), "--seconds", "0.05",
                          "--out", "run.npz", cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        assert f"{name}.npz: not a readable .npz model file" in proc.stderr
    proc = _biped_sim("state", str(paths["garbage"]), "--at", "0", "--out", "s.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "garbage.npz: not a readable .npz file" in proc.stderr


def test_biped_sim_state_refuses_data_it_could_not_write_back(tmp_path):
    bad = _rewrite_npz(_data(tmp_path), tmp_path / "half.npz",
                       gcstate=np.array([[0, 0.5, 0, 1]] * 4, float))
    proc = _biped_sim("state", str(bad), "--at", "0", "--out", "s.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "sliding flag" in proc.stderr
    assert not (tmp_path / "s.toml").exists()


# -- 5. pickling after rendering ------------------------------------------------------------
def test_env_pickles_and_deep_copies_after_rendering():
    pytest.importorskip("PIL")
    env = FiveLinkBipedEnv(render_mode="rgb_array")
    env.reset(seed=1)
    env.step(np.full(4, 0.2))
    frame = env.render()
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    a = np.array([0.1, -0.3, 0.5, 0.0])
    want = env.step(a)[0]
    for c in clones:
        np.testing.assert_array_equal(c.step(a)[0], want)
        assert c.render().shape == frame.shape     # the renderer is made again
    env.close()


def test_vector_env_pickles_after_rendering():
    pytest.importorskip("PIL")
    v = gym.make_vec("biped_env/FiveLinkBiped-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     render_mode="rgb_array")
    v.reset(seed=0)
    v.render()
    c = pickle.loads(pickle.dumps(v))
    frames = c.render()
    assert len(frames) == 2 and frames[0].shape == (360, 480, 3)
    acts = np.zeros((2, 4))
    np.testing.assert_array_equal(c.step(acts)[0], v.step(acts)[0])
    v.close()
    c.close()


def test_json_writers_go_through_the_atomic_helper():
    # every writer of the tools names the shared helper (no write_text / open(..., "w") left)
    root = TESTS.parent
    files = ["biped_env/tool/cli.py", "baselines/evaluate.py", "baselines/tune_pd.py",
             "training/compare.py", "training/train.py", "training/records.py", "baselines/cr/files.py",
             "biped_env/tool/simdata.py",
             "training/bench.py", "training/sweep.py", "training/threads.py"]
    for name in files:
        text = (root / name).read_text()
        assert ".write_text(" not in text, name
        assert 'open(args.json, "w")' not in text, name
