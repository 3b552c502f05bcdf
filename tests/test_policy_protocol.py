"""Policy interface contract: shapes, SB3-style predict, make()/names()/register(), config errors."""

from __future__ import annotations

import dataclasses
import importlib.util
import inspect
import subprocess
import sys

import numpy as np
import pytest

import agents
from agents.base import UnknownParameterError
from agents.gains import ThesisGains
from agents.saturation import Saturation
from lanenav_gym.errors import ConfigError

EXPECTED = [
    "thesis",
    "thesis-as-printed",
    "huang2009",
    "huang2009-as-printed",
    "pure-pursuit",
    "stanley",
    "samson",
    "clf-qp",
    "mpc",
]
FAST = EXPECTED[:7]


def _obs(n: int | None = None) -> np.ndarray:
    row = np.array([2.0, 0.3, 2.5, 0.35, 3.0, 0.38, 1.4, 0.02, 1.5, 1.0, 1.0], np.float32)
    return row if n is None else np.tile(row, (n, 1))


def test_observation_layout_matches_sim():
    obs_mod = pytest.importorskip("lanenav_gym.sim.obs")
    for name in ("OBS_A_X", "OBS_A_Y", "OBS_B_X", "OBS_B_Y", "OBS_C_X", "OBS_C_Y", "OBS_V", "OBS_OMEGA",
                 "OBS_VT", "OBS_LEFT_SEEN", "OBS_RIGHT_SEEN", "OBS_SIZE"):
        assert getattr(agents, name) == getattr(obs_mod, name), name
    assert agents.OBS_NAMES == obs_mod.OBS_NAMES


def test_names_and_default():
    assert agents.names()[: len(EXPECTED)] == EXPECTED
    assert agents.DEFAULT == "thesis"
    assert agents.make().name == "thesis"
    for n in EXPECTED:
        pol = agents.make(n)
        assert pol.name == n and isinstance(pol, agents.Policy)
    assert agents.make("Huang2009_as_printed").name == "huang2009-as-printed"


@pytest.mark.parametrize("name", FAST)
def test_act_shapes_and_dtype(name):
    pol = agents.make(name)
    a = pol.act(_obs())
    assert a.shape == (2,) and a.dtype == np.float64
    assert pol.act(_obs(1)).shape == (1, 2)
    b = pol.act(_obs(5))
    assert b.shape == (5, 2)
    np.testing.assert_array_equal(b[0], a)
    assert pol.act(list(map(float, _obs()))).shape == (2,)
    for bad in (np.zeros(10), np.zeros((3, 12)), np.zeros((2, 3, 11))):
        with pytest.raises(ValueError, match="shape"):
            pol.act(bad)


@pytest.mark.parametrize("name", FAST)
def test_predict_contract(name):
    pol = agents.make(name)
    act, state = pol.predict(_obs())
    assert act.shape == (2,) and state is None
    starts = np.array([True, False, True])
    act, state = pol.predict(_obs(3), state="s", episode_start=starts, deterministic=True)
    assert act.shape == (3, 2) and state == "s"
    np.testing.assert_array_equal(act, pol.act(_obs(3)))
    with pytest.raises(TypeError, match=r"\(obs, info\)"):
        pol.predict((_obs(), {}))
    with pytest.raises(TypeError, match=r"\(obs, info\)"):
        pol.predict((_obs(2), [{}, {}]))
    with pytest.raises(TypeError, match="dict"):
        pol.act({"obs": _obs()})
    pol.reset()
    pol.reset(np.array([True, False]))


def test_predict_signature_matches_sb3():
    params = list(inspect.signature(agents.Policy.predict).parameters)
    assert params == ["self", "observation", "state", "episode_start", "deterministic"]


def test_unknown_name_lists_names_and_close_matches():
    with pytest.raises(ValueError, match="Did you mean 'thesis'") as exc:
        agents.make("thesys")
    for n in EXPECTED:
        assert n in str(exc.value)
    with pytest.raises(ValueError, match="takes no path"):
        agents.make("thesis:some/model.zip")
    with pytest.raises(TypeError):
        agents.make(3)  # type: ignore[arg-type]


def test_unknown_gain_keyword():
    with pytest.raises(UnknownParameterError) as exc:
        agents.make("thesis", lambda_b=0.1)
    msg = str(exc.value)
    assert "lambda_b" in msg and "lambda_a" in msg and "k_ratio" in msg and "omega_max" in msg
    assert isinstance(exc.value, TypeError) and isinstance(exc.value, ConfigError)
    with pytest.raises(UnknownParameterError, match="'k1'"):
        agents.make("stanley", k1=1.0)
    with pytest.raises(TypeError, match="omega_maxx"):
        Saturation().replace(omega_maxx=1.0)


@pytest.mark.parametrize("name", EXPECTED)
@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_bad_gain_values_name_field_and_value(name, bad):
    if name in ("clf-qp", "mpc"):
        pytest.importorskip("cvxpy")
    field = next(iter(agents.tunable(name)))
    if field == "lookahead_offset" and bad == -1.0:
        bad = -5.0
    with pytest.raises(ConfigError) as exc:
        agents.make(name, **{field: bad})
    assert field in str(exc.value) and repr(bad).lstrip("-") in str(exc.value).replace("np.float64(", "")


def test_gain_array_errors():
    with pytest.raises(ConfigError, match=r"lambda_a\[1\]"):
        ThesisGains(lambda_a=np.array([0.1, -0.2]))
    with pytest.raises(ConfigError, match="elements"):
        ThesisGains(lambda_a=np.ones(3), lambda_v=np.ones(4) * 0.1)
    with pytest.raises(ConfigError, match="1-D"):
        ThesisGains(k1=np.ones((2, 2)))
    with pytest.raises(ConfigError, match="number"):
        ThesisGains(k1=True)  # type: ignore[arg-type]
    pol = agents.make("thesis", lambda_a=np.full(4, 0.2))
    with pytest.raises(ValueError, match="batch size 4"):
        pol.act(_obs(3))
    assert pol.act(_obs(4)).shape == (4, 2)


def test_gains_frozen_kratio_and_helpers():
    g = ThesisGains()
    assert (g.lambda_v, g.lambda_a, g.k1, g.k2, g.eps, g.rho_min) == (0.075, 0.15, 0.8, 50.0, 0.02, 0.1)
    assert g.kappa_r == pytest.approx(0.016)
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.k1 = 1.0  # type: ignore[misc]
    pol = agents.make("thesis", k_ratio=0.04)
    assert pol.gains.kappa_r == pytest.approx(0.04) and pol.gains.k2 == 50.0
    with pytest.raises(ConfigError, match="not both"):
        agents.make("thesis", k_ratio=0.04, k1=2.0)
    with pytest.raises(ConfigError, match="k_ratio"):
        agents.make("thesis", k_ratio=-1.0)
    arr = ThesisGains(lambda_a=np.array([0.1, 0.2]))
    with pytest.raises(ValueError):
        arr.lambda_a[0] = 5.0  # read-only
    assert arr.batch_size == 2 and g.batch_size is None
    assert arr.row(1) == ThesisGains(lambda_a=0.2)
    st = ThesisGains.stack([ThesisGains(), ThesisGains(k1=1.0)])
    np.testing.assert_array_equal(st.k1, [0.8, 1.0])
    assert g.replace(k_ratio=0.02).k1 == pytest.approx(1.0)
    assert hash(g) == hash(ThesisGains())


def test_saturation_config():
    pol = agents.make("huang2009-as-printed", omega_max=0.1, v_min=0.3, v_max_offset=0.1)
    a = pol.act(_obs(4))
    assert np.all(np.abs(a[:, 1]) <= 0.1) and np.all((a[:, 0] >= 0.3) & (a[:, 0] <= 1.6))
    assert pol.saturation == Saturation(v_min=0.3, v_max_offset=0.1, omega_max=0.1)
    for kw in ({"omega_max": 0.0}, {"v_min": float("nan")}, {"v_max_offset": float("inf")}):
        with pytest.raises(ConfigError, match=next(iter(kw))):
            Saturation(**kw)
    # v_t below v_min: v_max never drops below v_min
    lo, hi = Saturation().v_bounds(np.array([0.0]))
    assert lo[0] == hi[0] == 0.6
    with pytest.raises(ConfigError, match="Saturation"):
        agents.make("thesis", saturation=object())


def test_dt_and_blind_fallback():
    pol = agents.make("thesis-as-printed", dt=0.01)
    assert pol.dt == 0.01
    for bad in (0.0, -0.02, float("nan"), "x"):
        with pytest.raises(ConfigError, match="dt"):
            agents.make("thesis", dt=bad)
    blind = _obs()
    blind[9:] = 0.0
    np.testing.assert_array_equal(agents.make("thesis").act(blind), [0.6, 0.0])
    one = _obs()
    one[9] = 0.0  # one line seen: controllers run normally
    assert agents.make("thesis").act(one)[1] != 0.0
    assert agents.make("thesis", blind_fallback=False).act(blind)[1] != 0.0


def test_register_and_path_syntax():
    seen = {}

    class Dummy(agents.Policy):
        name = "dummy-agent"
        gains_cls = ThesisGains

        def _control(self, obs, gains, sat):
            return np.full(obs.shape[0], 1.0), np.zeros(obs.shape[0])

    def factory(path=None, **kw):
        seen["path"] = path
        seen["kw"] = kw
        return Dummy()

    agents.register("dummy-agent", factory)
    try:
        assert "dummy-agent" in agents.names()
        pol = agents.make("dummy-agent:models/x.zip", device="cpu")
        assert seen == {"path": "models/x.zip", "kw": {"device": "cpu"}}
        np.testing.assert_array_equal(pol.act(_obs()), [1.0, 0.0])
        with pytest.raises(ValueError, match="already registered"):
            agents.register("dummy-agent", lambda **kw: None)
        agents.register("dummy-agent", factory, overwrite=True)
        with pytest.raises(ValueError, match="empty model path"):
            agents.make("dummy-agent:")
    finally:
        agents._REGISTRY.pop("dummy-agent", None)
    with pytest.raises(ValueError, match="built-in"):
        agents.register("thesis", factory)
    with pytest.raises(TypeError):
        agents.register("x", 3)  # type: ignore[arg-type]


def test_rl_agents_not_yet_available_error():
    if importlib.util.find_spec("agents.rl") or importlib.util.find_spec("agents.sb3"):
        pytest.skip("an RL module exists; its own tests cover make('ppo:...')")
    with pytest.raises(ValueError, match="agents.rl"):
        agents.make("ppo:models/ppo.zip")


@pytest.mark.parametrize("name", EXPECTED)
def test_tunable_keys_are_accepted(name):
    if name in ("clf-qp", "mpc"):
        pytest.importorskip("cvxpy")
    space = agents.tunable(name)
    assert space
    mid = {}
    for k, (lo, hi, scale) in space.items():
        assert lo < hi and scale in ("log", "linear")
        mid[k] = float(np.sqrt(lo * hi)) if scale == "log" else 0.5 * (lo + hi)
    pol = agents.make(name, **mid)
    assert np.all(np.isfinite(pol.act(_obs())))
    if name == "thesis":
        assert "k_ratio" in space and "k1" not in space and "k2" not in space


def test_import_is_light():
    code = (
        "import sys, agents, lanenav_gym; "
        "heavy = [m for m in ('cvxpy', 'torch', 'stable_baselines3', 'cv2') if m in sys.modules]; "
        "print(heavy); sys.exit(1 if heavy else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
