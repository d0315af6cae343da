"""Parameters (report Table 3.1): the defaults of bipedparams.m, partial overrides, checks."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from biped_env import grounds
from biped_env.physics.params import DEFAULTS_FILE, defaults_dict, load_toml, make_params


def test_defaults_equal_bipedparams_m():
    # report Appendix C.1, value for value
    p = make_params()
    assert p.st == 0.01
    assert p.g == 9.81
    np.testing.assert_array_equal(p.robot.l, [0.8, 0.5, 0.5])
    np.testing.assert_array_equal(p.robot.r, [0.8 / 2, 0.5 / 2, 0.5 / 2])
    np.testing.assert_array_equal(p.robot.m, [5, 2, 1])
    np.testing.assert_array_equal(p.initstate.coordinates,
                                  [0, 1.3749, -0.0851, -0.1084, 0.2075, 0.2096, 0.2016])
    np.testing.assert_array_equal(p.initstate.speeds,
                                  [0.4867, -0.1135, -0.3789, -0.7304, -1.0236, 0.6357, 0.0386])
    np.testing.assert_array_equal(p.initstate.gcstate, [0, 1, 0, 1])
    gp = p.groundp
    assert (gp.ky, gp.by, gp.kx, gp.bx) == (10000, 500, 10000, 500)
    assert (gp.muk, gp.mus) == (0.6, 1.2)
    assert (p.knees.kk, p.knees.bk) == (1000, 100)
    assert p.knees.max == 160 * math.pi / 180
    assert p.knees.min == 0


def test_default_ground_is_minus5_to_1000_step_01():
    # groundp.ground = [-5:0.1:1000; zeros]: 10051 points
    ground = make_params().groundp.ground
    assert ground.shape == (2, 10051)
    x = ground[0]
    assert x[0] == -5.0 and x[-1] == 1000.0
    np.testing.assert_allclose(x, -5.0 + 0.1 * np.arange(10051), rtol=0, atol=1e-12)
    # the ground points sit on the decimetres (a standing foot crosses them: test_contact)
    np.testing.assert_allclose(x, np.round(x * 10) / 10, rtol=0, atol=1e-12)
    assert x[50] == 0.0
    assert np.all(np.diff(x) > 0)
    np.testing.assert_array_equal(ground[1], 0.0)


def test_default_substep():
    p = make_params()
    assert p.sim_dt == 0.002 and p.substeps == 5


def test_partial_dicts_override_only_their_fields():
    d = make_params()
    p = make_params(robot=dict(m=[6.0, 2.5, 1.5]), knees=dict(max=2.0),
                    groundp=dict(mus=0.9), initstate=dict(speeds=np.zeros(7)))
    np.testing.assert_array_equal(p.robot.m, [6.0, 2.5, 1.5])
    np.testing.assert_array_equal(p.robot.l, d.robot.l)
    np.testing.assert_array_equal(p.robot.r, d.robot.r)
    assert p.knees.max == 2.0
    assert (p.knees.kk, p.knees.bk, p.knees.min) == (d.knees.kk, d.knees.bk, d.knees.min)
    assert p.groundp.mus == 0.9
    assert (p.groundp.muk, p.groundp.ky, p.groundp.by, p.groundp.kx, p.groundp.bx) == (
        d.groundp.muk, d.groundp.ky, d.groundp.by, d.groundp.kx, d.groundp.bx)
    np.testing.assert_array_equal(p.groundp.ground, d.groundp.ground)
    np.testing.assert_array_equal(p.initstate.speeds, 0.0)
    np.testing.assert_array_equal(p.initstate.coordinates, d.initstate.coordinates)
    np.testing.assert_array_equal(p.initstate.gcstate, d.initstate.gcstate)
    assert (p.g, p.st, p.sim_dt) == (d.g, d.st, d.sim_dt)


def test_scalar_overrides():
    p = make_params(g=1.62, st=0.02, sim_dt=0.0005)
    assert (p.g, p.st, p.sim_dt, p.substeps) == (1.62, 0.02, 0.0005, 40)


def test_ground_from_builder_table_and_array():
    p = make_params(groundp=dict(ground={"builder": "slope", "degrees": 5.0}))
    np.testing.assert_array_equal(p.groundp.ground, grounds.slope(5.0))
    arr = np.array([[-1.0, 0.0, 2.0], [0.0, 0.1, 0.0]])
    np.testing.assert_array_equal(make_params(groundp=dict(ground=arr)).groundp.ground, arr)


def test_parameters_are_read_only():
    p = make_params()
    with pytest.raises(ValueError):
        p.robot.l[0] = 1.0
    with pytest.raises(AttributeError):   # a frozen dataclass
        p.st = 0.02


_GOOD_GROUND = np.array([[0.0, 1.0, 2.0], [0.0, 0.0, 0.0]])
BAD = [
    # non-positive lengths or masses
    (dict(robot=dict(l=[0.0, 0.5, 0.5])), "robot.l"),
    (dict(robot=dict(l=[0.8, -0.5, 0.5])), "robot.l"),
    (dict(robot=dict(m=[5.0, 2.0, 0.0])), "robot.m"),
    (dict(robot=dict(m=[-5.0, 2.0, 1.0])), "robot.m"),
    # r outside (0, l]
    (dict(robot=dict(r=[0.0, 0.25, 0.25])), "robot.r"),
    (dict(robot=dict(r=[0.4, 0.25, 0.51])), "robot.r"),
    (dict(robot=dict(r=[0.4, -0.1, 0.25])), "robot.r"),
    # ground x not strictly ascending, fewer than 2 points
    (dict(groundp=dict(ground=[[0.0, 2.0, 1.0], [0.0, 0.0, 0.0]])), "groundp.ground"),
    (dict(groundp=dict(ground=[[0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])), "groundp.ground"),
    (dict(groundp=dict(ground=[[0.0], [0.0]])), "groundp.ground"),
    # knees min >= max
    (dict(knees=dict(min=1.0, max=1.0)), "knees.min"),
    (dict(knees=dict(min=1.5, max=1.0)), "knees.min"),
    # negative stiffness, damping or friction
    (dict(knees=dict(kk=-1.0)), "knees.kk"),
    (dict(knees=dict(bk=-1.0)), "knees.bk"),
    (dict(groundp=dict(ky=-1.0)), "groundp.ky"),
    (dict(groundp=dict(by=-1.0)), "groundp.by"),
    (dict(groundp=dict(kx=-1.0)), "groundp.kx"),
    (dict(groundp=dict(bx=-1.0)), "groundp.bx"),
    (dict(groundp=dict(mus=-0.1, muk=-0.2)), "groundp.mus"),
    (dict(groundp=dict(muk=-0.1)), "groundp.muk"),
    # mus < muk
    (dict(groundp=dict(mus=0.5, muk=0.6)), "groundp.mus"),
    # st or sim_dt <= 0, st not a whole multiple of sim_dt
    (dict(st=0.0), "st"),
    (dict(st=-0.01), "st"),
    (dict(sim_dt=0.0), "sim_dt"),
    (dict(sim_dt=-0.001), "sim_dt"),
    (dict(st=0.01, sim_dt=0.003), "st"),
    (dict(st=0.01, sim_dt=0.02), "st"),
    # NaN or inf anywhere
    (dict(robot=dict(l=[0.8, np.nan, 0.5])), "robot.l"),
    (dict(robot=dict(r=[0.4, 0.25, np.inf])), "robot.r"),
    (dict(robot=dict(m=[np.nan, 2.0, 1.0])), "robot.m"),
    (dict(initstate=dict(coordinates=[0, np.inf, 0, 0, 0, 0, 0])), "initstate.coordinates"),
    (dict(initstate=dict(speeds=[np.nan] * 7)), "initstate.speeds"),
    (dict(initstate=dict(gcstate=[np.nan, 1, 0, 1])), "initstate.gcstate"),
    (dict(knees=dict(kk=np.inf)), "knees.kk"),
    (dict(knees=dict(max=np.nan)), "knees.max"),
    (dict(groundp=dict(ky=np.nan)), "groundp.ky"),
    (dict(groundp=dict(mus=np.inf)), "groundp.mus"),
    (dict(groundp=dict(ground=[[0.0, 1.0, np.nan], [0.0, 0.0, 0.0]])), "groundp.ground"),
    (dict(groundp=dict(ground=[[0.0, 1.0, 2.0], [0.0, np.inf, 0.0]])), "groundp.ground"),
    (dict(g=np.nan), "g"),
    (dict(st=np.inf), "st"),
    (dict(sim_dt=np.nan), "sim_dt"),
    # wrong shapes
    (dict(robot=dict(l=[0.8, 0.5])), "robot.l"),
    (dict(robot=dict(m=[[5.0, 2.0, 1.0]])), "robot.m"),
    (dict(initstate=dict(coordinates=np.zeros(6))), "initstate.coordinates"),
    (dict(initstate=dict(speeds=np.zeros(8))), "initstate.speeds"),
    (dict(initstate=dict(gcstate=[0, 1, 0])), "initstate.gcstate"),
    (dict(groundp=dict(ground=np.zeros((3, 4)))), "groundp.ground"),
    (dict(groundp=dict(ground=np.arange(5.0))), "groundp.ground"),
    # a sliding flag that is neither 0 nor 1
    (dict(initstate=dict(gcstate=[0, 0.5, 0, 1])), "initstate.gcstate"),
    # not numbers, unknown fields
    (dict(knees=dict(kk="stiff")), "knees.kk"),
    (dict(g="9.81"), "g"),
    (dict(robot=dict(mass=[5.0, 2.0, 1.0])), "robot"),
    (dict(groundp=dict(mu=0.5)), "groundp"),
    (dict(knees=dict(limit=1.0)), "knees"),
    (dict(initstate=dict(position=np.zeros(7))), "initstate"),
]


@pytest.mark.parametrize("kwargs, field", BAD, ids=[f"{f}-{i}" for i, (_, f) in enumerate(BAD)])
def test_bad_values_raise_value_error_naming_the_field(kwargs, field):
    # the field as a whole word: "st" must not be found in "must"
    with pytest.raises(ValueError, match=rf"(?<![\w.]){re.escape(field)}(?!\w)"):
        make_params(**kwargs)


def test_a_good_small_ground_is_accepted():
    p = make_params(groundp=dict(ground=_GOOD_GROUND))
    np.testing.assert_array_equal(p.groundp.ground, _GOOD_GROUND)


def test_shipped_toml_is_the_defaults():
    d = load_toml(DEFAULTS_FILE)
    assert d == defaults_dict()
    p, q = make_params(base=d), make_params()
    np.testing.assert_array_equal(p.groundp.ground, q.groundp.ground)
    np.testing.assert_array_equal(p.robot.m, q.robot.m)
    assert (p.st, p.g, p.sim_dt, p.knees) == (q.st, q.g, q.sim_dt, q.knees)


def test_load_toml_parameter_file(tmp_path):
    f = tmp_path / "myparams.toml"
    f.write_text('st = 0.02\n'
                 '[robot]\nm = [6.0, 2.0, 1.0]\n'
                 '[groundp]\nmus = 1.0\nground = { builder = "slope", degrees = 3.0 }\n'
                 '[knees]\nmax = 2.5\n')
    p = make_params(base=load_toml(f))
    d = make_params()
    assert p.st == 0.02 and p.sim_dt == d.sim_dt
    np.testing.assert_array_equal(p.robot.m, [6.0, 2.0, 1.0])
    np.testing.assert_array_equal(p.robot.l, d.robot.l)
    assert p.groundp.mus == 1.0 and p.groundp.muk == d.groundp.muk
    np.testing.assert_array_equal(p.groundp.ground, grounds.slope(3.0))
    assert p.knees.max == 2.5 and p.knees.kk == d.knees.kk
    # keyword arguments override the file, field by field
    p2 = make_params(robot=dict(m=[7.0, 2.0, 1.0]), base=load_toml(f))
    np.testing.assert_array_equal(p2.robot.m, [7.0, 2.0, 1.0])
    assert p2.st == 0.02


def test_bad_parameter_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("st = = 0.02\n")
    with pytest.raises(ValueError, match="bad.toml"):
        load_toml(bad)
    with pytest.raises(ValueError, match="missing.toml"):
        load_toml(tmp_path / "missing.toml")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[robots]\nm = [1.0, 1.0, 1.0]\n")
    with pytest.raises(ValueError, match="robots"):
        make_params(base=load_toml(unknown))
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[groundp]\nmus = 0.1\n")
    with pytest.raises(ValueError, match="groundp.mus"):
        make_params(base=load_toml(wrong))
