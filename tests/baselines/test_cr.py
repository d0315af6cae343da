"""The clustered-regression controller: PCR algebra, clustering, teach, files, predict."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import cr
from baselines._switch import switch_legs_moments, switch_legs_state
from baselines.cr import ClusteredRegressionController, teach


# --- synthetic gait-like data -----------------------------------------------------------------
def _synthetic(T: int = 4000, seed: int = 0) -> tuple[dict, np.ndarray]:
    """A periodic trajectory (period 100 samples) in the 16-value state and moments from a
    known piecewise-linear map of the state, four pieces along the cycle. Both tips stay
    down, so the legs are never switched. Returns (data, phase)."""
    rng = np.random.default_rng(seed)
    phase = 2 * np.pi * np.arange(T) / 100.0 + 0.02 * np.cumsum(rng.normal(size=T)) / np.sqrt(T)
    state = np.zeros((T, 16))
    amp = np.array([0.05, 0.1, 0.3, 0.25, 0.4, 0.35])
    shift = np.array([0.0, 0.5, 1.0, 2.5, 1.7, 3.9])
    state[:, 0] = 0.5 * np.arange(T) * 0.01
    state[:, 1:7] = np.array([1.3, 0.0, 0.0, 0.0, 0.3, 0.3]) + amp * np.cos(phase[:, None] + shift)
    state[:, 7] = 0.5
    state[:, 8:14] = -amp * np.sin(phase[:, None] + shift) * 2 * np.pi
    state[:, 1:14] += 0.01 * rng.normal(size=(T, 13))
    state[:, 14:16] = 1.0
    piece = (np.floor(np.mod(phase, 2 * np.pi) / (np.pi / 2))).astype(int)
    W = np.random.default_rng(100).normal(size=(4, 4, 15)) * 5
    b = np.random.default_rng(101).normal(size=(4, 4)) * 10
    controls = np.einsum("tij,tj->ti", W[piece], state[:, 1:]) + b[piece]
    return {"state": state, "controls": controls, "st": 0.01}, phase


def _r2(y: np.ndarray, yhat: np.ndarray) -> np.ndarray:
    return 1.0 - np.sum((y - yhat) ** 2, axis=0) / np.sum((y - y.mean(axis=0)) ** 2, axis=0)


# --- PCR algebra --------------------------------------------------------------------------------
def _cluster(N: int = 300, seed: int = 2) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    mix = rng.normal(size=(15, 15)) * np.linspace(3, 0.05, 15)[None, :]
    U = rng.normal(size=(N, 15)) @ mix.T + rng.normal(size=15)
    Y = U @ rng.normal(size=(15, 4)) + 0.1 * rng.normal(size=(N, 4)) + rng.normal(size=4)
    return U, Y


@pytest.mark.parametrize("n", [1, 4, 8, 15])
def test_pcr_matches_direct_pca_and_least_squares(n):
    U, Y = _cluster()
    m = cr.pcr(U, Y, n)
    assert m.n == n
    # direct computation: PCA of the covariance, then least squares of y on the scores
    mu, my = U.mean(0), Y.mean(0)
    lam, vec = np.linalg.eigh(np.cov(U.T))
    P = vec[:, ::-1][:, :n]
    X = (U - mu) @ P
    coef, *_ = np.linalg.lstsq(np.column_stack([np.ones(len(X)), X]), Y, rcond=None)
    Uq = np.random.default_rng(9).normal(size=(50, 15)) * 2 + mu
    direct = coef[0] + (Uq - mu) @ P @ coef[1:]
    np.testing.assert_allclose(m.estimate(Uq), direct, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(m.Cu0, mu, atol=1e-12)
    np.testing.assert_allclose(m.Cy0, my, atol=1e-12)
    # Table 3.2's fields: Pxx0 = inverse latent covariance, x = Pxx0 Rxu0 (u - Cu0)
    inv_cov = np.linalg.inv(np.atleast_2d(np.cov(X.T)))
    np.testing.assert_allclose(m.Pxx0, inv_cov, rtol=1e-8, atol=1e-12 * np.abs(inv_cov).max())
    loadings = (m.Pxx0 @ m.Rxu0).T
    np.testing.assert_allclose(loadings @ loadings.T, P @ P.T, atol=1e-9)   # same subspace
    xs = (U - mu) @ loadings
    np.testing.assert_allclose(m.Rxu0, (xs.T @ (U - mu)) / (len(U) - 1), rtol=1e-6, atol=1e-9)
    zs = xs / np.sqrt(np.diag(np.linalg.inv(m.Pxx0)))
    np.testing.assert_allclose(np.cov(zs.T), np.eye(n), atol=1e-8)
    # (the last of 15 latents has the smallest variance: its column is the least well
    # conditioned, 1e-6 relative apart between numpy builds)
    np.testing.assert_allclose(m.Ryz0, (Y - my).T @ zs / (len(U) - 1), rtol=1e-5, atol=1e-9)
    # with every component, PCR is ordinary least squares on u
    if n == 15:
        full, *_ = np.linalg.lstsq(np.column_stack([np.ones(len(U)), U]), Y, rcond=None)
        np.testing.assert_allclose(m.estimate(Uq), full[0] + Uq @ full[1:], rtol=1e-6, atol=1e-6)


def test_pcr_rank_guard_small_cluster():
    U, Y = _cluster(N=5)
    m = cr.pcr(U, Y, 8)
    assert m.n == 4  # 5 samples span 4 directions
    lam = np.diag(np.linalg.inv(m.Pxx0))
    assert np.all(lam > 0) and np.all(np.isfinite(m.gain()))
    # a constant direction is left out, not inverted
    U2 = U.copy()
    U2[:] = U2[0]
    m2 = cr.pcr(U2, Y, 8)
    assert m2.n == 0
    np.testing.assert_allclose(m2.estimate(U[:2]), np.tile(Y.mean(0), (2, 1)))
    one = cr.pcr(U[:1], Y[:1], 3)
    assert one.n == 0


# --- clustering -----------------------------------------------------------------------------------
def test_clustering_deterministic_for_a_seed():
    data, _ = _synthetic(2000)
    U, _, _ = cr.preprocess(data, 1)
    I1, C1 = cr.operatingpoints(U, 12, 10, seed=5)
    I2, C2 = cr.operatingpoints(U, 12, 10, seed=5)
    np.testing.assert_array_equal(I1, I2)
    np.testing.assert_array_equal(C1, C2)
    assert set(np.unique(I1)) == set(range(12))
    for k in range(12):
        np.testing.assert_allclose(C1[k], U[I1 == k].mean(0))
    m1, _ = teach(data, 12, 6, starti=1, seed=5)
    m2, _ = teach(data, 12, 6, starti=1, seed=5)
    for a, b in zip(m1, m2):
        for f in cr.MODEL_FIELDS:
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_clusters_lie_along_the_trajectory():
    data, phase = _synthetic(3000)
    U, _, _ = cr.preprocess(data, 1)
    I, _ = cr.operatingpoints(U, 10, 10, seed=0)
    ph = np.mod(phase, 2 * np.pi)
    for k in range(10):
        # each cluster covers one arc of the cycle: its members' phases have a small spread
        z = np.exp(1j * ph[I == k])
        assert np.abs(z.mean()) > 0.9


# --- teach -----------------------------------------------------------------------------------------
def test_teach_fields_and_held_out_fit_on_piecewise_linear_map():
    data, _ = _synthetic(5000)
    train = {"state": data["state"][:4000], "controls": data["controls"][:4000]}
    model, dataprop = teach(train, Nop=20, n=8, starti=1)
    assert len(model) == 20
    for m in model:
        assert m.Cu0.shape == (15,) and m.Cy0.shape == (4,)
        assert m.Pxx0.shape == (m.n, m.n) and m.Rxu0.shape == (m.n, 15) and m.Ryz0.shape == (4, m.n)
        assert 1 <= m.n <= 8
    assert dataprop.inputmean.shape == (15,) and dataprop.outputvariance.shape == (4,)
    np.testing.assert_allclose(dataprop.outputmean, train["controls"].mean(0))
    np.testing.assert_allclose(dataprop.outputvariance, train["controls"].var(0, ddof=1))
    np.testing.assert_allclose(dataprop.inputmean[:6], train["state"][:, 1:7].mean(0))
    assert np.all(dataprop.inputvariance[13:] == 1.0)  # the constant sensors keep variance 1
    ctrl = ClusteredRegressionController(model, dataprop)
    held = ctrl.replay(data["state"][4000:])
    r2 = _r2(data["controls"][4000:], held)
    assert np.all(r2 >= 0.9), r2


def test_teach_rows_are_one_based_and_inclusive():
    data, _ = _synthetic(600)
    _, Y, dp = cr.preprocess(data, starti=101, stopi=500)
    assert Y.shape == (400, 4)
    np.testing.assert_allclose(dp.outputmean, data["controls"][100:500].mean(0))


def test_teach_switches_to_left_swings_frame():
    # a state that says "the right leg swings" is switched before standardizing
    data, _ = _synthetic(600)
    state = data["state"].copy()
    U0, Y0, dp0 = cr.preprocess({"state": state, "controls": data["controls"]}, 1, initswitch=1)
    mirrored = switch_legs_state(state)
    U1, Y1, dp1 = cr.preprocess({"state": mirrored, "controls": switch_legs_moments(data["controls"])},
                                1, initswitch=0)
    np.testing.assert_allclose(U0, U1)
    np.testing.assert_allclose(Y0, Y1)


@pytest.mark.parametrize("bad, match", [
    (dict(state=np.zeros((500, 15)), controls=np.zeros((500, 4))), r"state must have shape \(T, 16\)"),
    (dict(state=np.zeros((500, 16)), controls=np.zeros((500, 3))), r"controls must have shape \(T, 4\)"),
    (dict(state=np.zeros((500, 16)), controls=np.zeros((499, 4))), "same number of rows"),
    (dict(state=np.zeros((500, 16))), "no field 'controls'"),
    (dict(state=np.zeros(16), controls=np.zeros(4)), r"state must have shape"),
])
def test_teach_rejects_bad_shapes(bad, match):
    with pytest.raises(ValueError, match=match):
        teach(bad, starti=1)


def test_teach_rejects_bad_data_and_parameters():
    data, _ = _synthetic(400)
    nan = {"state": data["state"].copy(), "controls": data["controls"]}
    nan["state"][123, 5] = np.nan
    with pytest.raises(ValueError, match="NaN or inf in row 124"):
        teach(nan, Nop=4, n=4, starti=1)
    nanc = {"state": data["state"], "controls": data["controls"].copy()}
    nanc["controls"][200, 0] = np.inf
    with pytest.raises(ValueError, match="controls has NaN or inf in row 201"):
        teach(nanc, Nop=4, n=4, starti=1)
    with pytest.raises(ValueError, match="too few samples for Nop = 50"):
        teach(data, Nop=50, n=8, starti=1)
    with pytest.raises(ValueError, match="n .16. must not exceed the input dimension"):
        teach(data, Nop=2, n=16, starti=1)
    with pytest.raises(ValueError, match="starti .2001. must not be past stopi"):
        teach(data)  # 400 rows: the default starti skips them all
    with pytest.raises(ValueError, match="stopi .401. is past"):
        teach(data, Nop=2, n=2, starti=1, stopi=401)
    for kw in (dict(Nop=0), dict(n=0), dict(epochs=0), dict(Nop=2.5), dict(starti=0)):
        with pytest.raises(ValueError):
            teach(data, **{"starti": 1, **kw})


def test_teach_accepts_objects_and_control_field():
    data, _ = _synthetic(1000)

    class Sim:
        state = data["state"]
        controls = data["controls"]
        st = 0.01

    m1, d1 = teach(Sim(), 5, 4, starti=1)
    m2, d2 = teach({"state": data["state"], "control": data["controls"]}, 5, 4, starti=1)
    np.testing.assert_array_equal(m1[0].Ryz0, m2[0].Ryz0)
    np.testing.assert_array_equal(d1.inputmean, d2.inputmean)


# --- switch detection -------------------------------------------------------------------------
def _pose(left_ahead: bool, sL: float, sR: float) -> np.ndarray:
    o = np.zeros(16)
    o[1] = 1.3
    o[3], o[4] = (0.3, -0.2) if left_ahead else (-0.2, 0.3)
    o[14], o[15] = sL, sR
    return o


def test_switch_detection_rule():
    # DSP with left behind, left lifts, lands ahead: the switch toggles on its second sample down
    seq = [_pose(False, 1, 1)] * 3 + [_pose(True, 0, 1)] * 4 + [_pose(True, 1, 1)] * 3
    sw = cr.detect_switch(np.array(seq))
    np.testing.assert_array_equal(sw, [1, 1, 1, 1, 1, 1, 1, 1, 0, 0])
    # a touch behind the stance tip (a scuff) starts no step
    seq = [_pose(False, 1, 1)] * 2 + [_pose(False, 0, 1)] * 2 + [_pose(False, 1, 1)] * 4
    assert np.all(cr.detect_switch(np.array(seq)) == 1)
    # one sample down is not enough
    seq = [_pose(True, 0, 1), _pose(True, 1, 1), _pose(True, 0, 1), _pose(True, 0, 1)]
    assert np.all(cr.detect_switch(np.array(seq)) == 1)
    with pytest.raises(ValueError, match="initswitch"):
        cr.SwitchDetector(1, 2)


# --- controller ------------------------------------------------------------------------------
def _small_model(seed: int = 0):
    data, _ = _synthetic(1200, seed)
    return teach(data, Nop=6, n=5, starti=1)


def test_regression_weights_nearest_model():
    model, dp = _small_model()
    ctrl = ClusteredRegressionController(model, dp, sigma2=1e-6)
    u = model[2].Cu0 + 1e-3
    np.testing.assert_allclose(ctrl.regress(u)[0], model[2].estimate(u), rtol=1e-9, atol=1e-9)
    wide = ClusteredRegressionController(model, dp, sigma2=1e9)
    mean_est = np.mean([m.estimate(u) for m in model], axis=0)
    np.testing.assert_allclose(wide.regress(u)[0], mean_est, rtol=1e-6)
    # far from every cluster the weights do not underflow
    assert np.all(np.isfinite(ctrl.regress(np.full(15, 1e3))))


def test_predict_interface_batch_memory_and_saturation():
    model, dp = _small_model()
    ctrl = ClusteredRegressionController(model, dp)
    data, _ = _synthetic(50)
    obs = data["state"][:2]
    a, mem = ctrl.predict(obs[0])
    assert a.shape == (4,) and a.dtype == np.float32 and mem.shape == (1, 3)
    ab, memb = ctrl.predict(obs, state=None, episode_start=np.array([True, True]))
    assert ab.shape == (2, 4) and memb.shape == (2, 3)
    a0, _ = ClusteredRegressionController(model, dp).predict(obs[0])
    a1, _ = ClusteredRegressionController(model, dp).predict(obs[1])
    np.testing.assert_array_equal(ab, np.stack([a0, a1]))
    np.testing.assert_allclose(ab[0], np.clip(ctrl.replay(obs[:1])[0] / 50.0, -1, 1), rtol=1e-6)
    # saturation is the env's: clip to [-1, 1], nothing else
    big = ClusteredRegressionController(model, dp, max_torque=1e-3)
    a_big, _ = big.predict(obs[0])
    assert np.all(np.abs(a_big) == 1.0)
    # 15 values (x0 left out) give the same action
    a15, _ = ClusteredRegressionController(model, dp).predict(obs[0, 1:])
    np.testing.assert_array_equal(a15, a0)
    with pytest.raises(ValueError, match="shape"):
        ctrl.predict(np.zeros(7))
    with pytest.raises(ValueError, match="state must be the memory"):
        ctrl.predict(obs, state=np.zeros((3, 3)))


def test_predict_memory_follows_switch_and_episode_start():
    model, dp = _small_model()
    ctrl = ClusteredRegressionController(model, dp)
    seq = [_pose(False, 1, 1)] * 2 + [_pose(True, 0, 1)] * 2 + [_pose(True, 1, 1)] * 2
    state = None
    for o in seq:
        _, state = ctrl.predict(o[None], state, np.array([state is None]))
    assert state[0, 0] == 0  # the right leg swings now
    # the switched frame: a mirrored state with the other switch gives mirrored moments
    o = seq[-1]
    m_right = ctrl.moments_at(o[None], np.array([0]))[0]
    m_left = ctrl.moments_at(switch_legs_state(o)[None], np.array([1]))[0]
    np.testing.assert_allclose(m_right, switch_legs_moments(m_left))
    _, state = ctrl.predict(seq[0][None], state, np.array([True]))
    assert state[0, 0] == 1


def test_controller_argument_errors(tmp_path):
    model, dp = _small_model()
    with pytest.raises(ValueError, match="needs its dataprop"):
        ClusteredRegressionController(model)
    with pytest.raises(ValueError, match="sigma2"):
        ClusteredRegressionController(model, dp, sigma2=0.0)
    with pytest.raises(ValueError, match=r"H1 must have shape \(15, 15\)"):
        ClusteredRegressionController(model, dp, H1=np.eye(16))
    bad = [{**{f: getattr(model[0], f) for f in cr.MODEL_FIELDS}, "Cu0": np.zeros(14)}]
    with pytest.raises(ValueError, match=r"model\[0\].Cu0 must have shape \(15,\)"):
        ClusteredRegressionController(bad, dp)
    with pytest.raises(ValueError, match="no such model file"):
        ClusteredRegressionController(tmp_path / "none.npz")


# --- files -----------------------------------------------------------------------------------------
def _ragged_model():
    model, dp = _small_model()
    U, Y = _cluster(N=4)
    model = list(model) + [cr.pcr(U, Y, 5), cr.pcr(U[:1], Y[:1], 5)]  # n = 3 and n = 0
    return model, dp


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_save_load_round_trip_exact(tmp_path, suffix):
    model, dp = _ragged_model()
    path = cr.save_model(tmp_path / f"m{suffix}", model, dp, info={"Nop": len(model), "note": "x"})
    m2, dp2 = cr.load_model(path)
    assert len(m2) == len(model)
    for a, b in zip(model, m2):
        for f in cr.MODEL_FIELDS:
            assert getattr(a, f).shape == getattr(b, f).shape
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    for f in cr.DATAPROP_FIELDS:
        np.testing.assert_array_equal(getattr(dp, f), getattr(dp2, f))
    assert cr.load_model_info(path) == {"Nop": len(model), "note": "x"}
    c1 = ClusteredRegressionController(model, dp)
    c2 = ClusteredRegressionController(path)
    o = _synthetic(5)[0]["state"][3]
    np.testing.assert_array_equal(c1.predict(o)[0], c2.predict(o)[0])


def test_mat_file_has_report_layout(tmp_path):
    import scipy.io
    model, dp = _small_model()
    cr.save_model(tmp_path / "pdmodel.mat", model, dp)
    mat = scipy.io.loadmat(tmp_path / "pdmodel.mat")
    assert mat["model"].shape == (1, len(model))
    assert set(mat["model"].dtype.names) == set(cr.MODEL_FIELDS)
    assert set(mat["dataprop"].dtype.names) == set(cr.DATAPROP_FIELDS)
    assert mat["model"][0, 0]["Rxu0"].shape == (model[0].n, 15)
    # a file as Matlab users write it (vectors as columns, no info) loads as well
    struct = np.empty((1, len(model)), dtype=[(f, object) for f in cr.MODEL_FIELDS])
    for i, m in enumerate(model):
        for f in cr.MODEL_FIELDS:
            a = getattr(m, f)
            struct[0, i][f] = a.reshape(-1, 1) if a.ndim == 1 else a
    scipy.io.savemat(tmp_path / "matlab.mat", {"model": struct, "dataprop": {
        f: getattr(dp, f).reshape(-1, 1) for f in cr.DATAPROP_FIELDS}})
    m2, dp2 = cr.load_model(tmp_path / "matlab.mat")
    np.testing.assert_array_equal(m2[1].Cu0, model[1].Cu0)
    np.testing.assert_array_equal(dp2.inputvariance, dp.inputvariance)


def test_bad_model_files(tmp_path):
    model, dp = _small_model()
    with pytest.raises(ValueError, match="end in .npz or .mat"):
        cr.save_model(tmp_path / "m.pkl", model, dp)
    with pytest.raises(ValueError, match="end in .npz or .mat"):
        cr.load_model(tmp_path / "m.txt")
    with pytest.raises(ValueError, match="no such model file"):
        cr.load_model(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable .npz"):
        cr.load_model(tmp_path / "junk.npz")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(ValueError, match="not a readable .mat"):
        cr.load_model(tmp_path / "junk.mat")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="not a clustered-regression model file"):
        cr.load_model(tmp_path / "other.npz")
    import scipy.io
    scipy.io.savemat(tmp_path / "nomodel.mat", {"dataprop": {"inputmean": np.zeros(15)}})
    with pytest.raises(ValueError, match="no variable 'model'"):
        cr.load_model(tmp_path / "nomodel.mat")
    path = cr.save_model(tmp_path / "m.npz", model, dp)
    z = dict(np.load(path))
    del z["model_2_Ryz0"]
    np.savez(tmp_path / "cut.npz", **z)
    with pytest.raises(ValueError, match=r"local model 2 lacks \['Ryz0'\]"):
        cr.load_model(tmp_path / "cut.npz")
    z = dict(np.load(path))
    z["dataprop_outputvariance"] = -np.ones(4)
    np.savez(tmp_path / "neg.npz", **z)
    with pytest.raises(ValueError, match="outputvariance must be positive"):
        cr.load_model(tmp_path / "neg.npz")


# --- several runs -----------------------------------------------------------------------------
def test_teach_runs_pools_runs_and_matches_teach_for_one():
    data, _ = _synthetic(3000)
    m1, d1 = teach(data, 8, 5, starti=1001)
    m2, d2 = cr.teach_runs([data], 8, 5, starti=1001)
    for a, b in zip(m1, m2):
        np.testing.assert_array_equal(a.Ryz0, b.Ryz0)
    first = {"state": data["state"][:1500], "controls": data["controls"][:1500]}
    second = {"state": data["state"][1500:], "controls": data["controls"][1500:]}
    _, dp = cr.teach_runs([first, second], 8, 5, starti=[101, 1], stopi=[None, 1000])
    pooled = np.concatenate([data["controls"][100:1500], data["controls"][1500:2500]])
    np.testing.assert_allclose(dp.outputmean, pooled.mean(0))
    with pytest.raises(ValueError, match=r"runs\[1\].state must have shape"):
        cr.teach_runs([first, {"state": np.zeros((10, 3)), "controls": np.zeros((10, 4))}], 2, 2)
    with pytest.raises(ValueError, match="one value or one per run"):
        cr.teach_runs([first, second], 2, 2, starti=[1, 1, 1])
    with pytest.raises(ValueError, match="non-empty sequence"):
        cr.teach_runs([], 2, 2)


def test_switch_frame_detected_per_run():
    # the second run starts in its own first step: its frame does not continue the first's
    seq = [_pose(False, 1, 1)] * 3 + [_pose(True, 0, 1)] * 4 + [_pose(True, 1, 1)] * 3
    run = {"state": np.array(seq), "controls": np.tile([1.0, 2.0, 3.0, 4.0], (len(seq), 1))}
    u, y = cr.select_rows(run, 1)
    np.testing.assert_array_equal(y[:8], np.tile([1.0, 2.0, 3.0, 4.0], (8, 1)))
    np.testing.assert_array_equal(y[8:], np.tile([2.0, 1.0, 4.0, 3.0], (2, 1)))
    u2, y2 = cr.select_rows(run, 9)
    np.testing.assert_array_equal(y2, y[8:])  # rows before starti still drive the switch


# --- the documented command --------------------------------------------------------------------
@pytest.mark.slow
def test_teach_default_command_smoke(tmp_path):
    import subprocess
    import sys
    out = tmp_path / "m.npz"
    cmd = [sys.executable, "-m", "baselines.teach_default", "--variant", "dagger", "--seconds", "0.5",
           "--runs", "2", "--runs-seconds", "0.3", "--dagger-iters", "1", "--dagger-episodes", "1",
           "--dagger-seconds", "0.2", "--validate-seconds", "0.2", "--validate-starts", "2",
           "--Nop", "2", "--n", "2", "--starti", "1", "--out", str(out),
           "--mat", "--data-out", str(tmp_path / "pd.npz"), "--backend", "reference"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    model, dp = cr.load_model(out)
    m2, _ = cr.load_model(out.with_suffix(".mat"))
    assert len(model) == len(m2) == 2
    info = cr.load_model_info(out)
    assert info["config"]["variant"] == "dagger" and info["config"]["Nop"] == 2
    assert info["command"].startswith("python -m baselines.teach_default --variant dagger")
    # the saved PD data teaches the same model again
    import biped_env
    data = biped_env.load(tmp_path / "pd.npz")
    assert len(data) == 51
    bad = subprocess.run([sys.executable, "-m", "baselines.teach_default", "--seconds", "0.05",
                          "--out", str(tmp_path / "x.npz")], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "starti" in bad.stderr


# --- on PD gait data (slow: simulations) ----------------------------------------------------------
def _backend() -> str:
    from biped_env.tool.backend import resolve_backend
    return resolve_backend("auto")


#: The PD preset whose gait the shipped model is taught from (teach_default's default).
TEACH = "teach"


@pytest.fixture(scope="module")
def pd_data():
    from baselines.teach_default import pd_run
    return pd_run(40.0, backend=_backend(), preset=TEACH)


@pytest.mark.slow
def test_pd_moments_reproduced_on_held_out_data(pd_data):
    assert not pd_data.meta["terminated"], "the PD controller must walk for this test"
    model, dp = teach(pd_data, Nop=20, n=8, starti=501, stopi=3000)
    ctrl = ClusteredRegressionController(model, dp)
    est = ctrl.replay(pd_data.state)  # the switch signal needs the run from its start
    r2 = _r2(pd_data.controls[3000:], est[3000:])
    assert np.all(r2 >= 0.9), r2
    # the controller's switch detection agrees with the PD controller's, sample by sample
    from baselines.pd import M_LEFT_SWINGS, PDController
    pd = PDController(preset=TEACH)
    sw_pd = []
    for o in pd_data.state:
        pd.moments(o)
        sw_pd.append(pd.memory[M_LEFT_SWINGS])
    np.testing.assert_array_equal(cr.detect_switch(pd_data.state, 1, pd_data.robot), sw_pd)


@pytest.mark.slow
def test_shipped_controller_walks_beside_pd():
    from baselines.pd import PDController
    from baselines.teach_default import walk
    w_cr = walk(ClusteredRegressionController(), 60.0, backend=_backend())
    w_pd = walk(PDController(preset=TEACH), 60.0, backend=_backend())
    assert not w_cr.fell and w_cr.time >= 60.0 - 1e-9
    assert abs(w_cr.speed - w_pd.speed) <= 0.15 * w_pd.speed, (w_cr.speed, w_pd.speed)


@pytest.mark.slow
def test_shipped_controller_with_evaluate_policy():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    import biped_env
    venv = make_vec_env(biped_env.ENV_ID, n_envs=2, seed=0,
                        env_kwargs={"max_episode_steps": 300, "backend": _backend()})
    mean, _ = evaluate_policy(ClusteredRegressionController(), venv, n_eval_episodes=2)
    # 300 healthy steps, forward at about 0.5 m/s: reward about 300 + 0.5 * 300
    assert mean > 400, mean


@pytest.mark.slow
def test_documented_command_reteaches_a_walker(tmp_path):
    import json
    import subprocess
    import sys
    out = tmp_path / "pdmodel.npz"
    res = subprocess.run([sys.executable, "-m", "baselines.teach_default", "--out", str(out),
                          "--check", "60"], capture_output=True, text=True, timeout=1800)
    assert res.returncode == 0, res.stderr
    walks = json.loads(res.stdout.strip().splitlines()[-1])
    assert not walks["cr"]["fell"] and walks["cr"]["time"] >= 60.0 - 1e-9, walks
    assert abs(walks["cr"]["speed"] - walks["pd"]["speed"]) <= 0.15 * walks["pd"]["speed"], walks
    assert cr.load_model_info(out)["config"]["variant"] == "dagger"
