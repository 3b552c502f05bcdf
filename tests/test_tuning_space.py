"""GainSpace: unit-box maps, bounds validation, per-row gains in batched policies."""

from __future__ import annotations

import numpy as np
import pytest

import agents
from lanenav_gym.errors import ConfigError
from tuning.space import GainSpace, Param


def test_thesis_space_tunes_the_ratio_not_k1_k2():
    sp = GainSpace.from_controller("thesis")
    assert sp.names == ("lambda_v", "lambda_a", "k_ratio")
    np.testing.assert_allclose(sp.defaults(), [0.075, 0.15, 0.8 / 50.0])


def test_unit_round_trip_log_and_linear():
    sp = GainSpace("thesis", (Param("lambda_v", 0.01, 1.0, "log"), Param("lambda_a", 0.0, 2.0, "linear")))
    u = np.array([[0.0, 0.0], [0.5, 0.5], [1.0, 1.0]])
    v = sp.from_unit(u)
    np.testing.assert_allclose(v[:, 0], [0.01, 0.1, 1.0])  # geometric midpoint on a log scale
    np.testing.assert_allclose(v[:, 1], [0.0, 1.0, 2.0])
    np.testing.assert_allclose(sp.to_unit(v), u, atol=1e-12)
    # out-of-box unit values are clipped to the bounds
    np.testing.assert_allclose(sp.from_unit([[-3.0, 7.0]]), [[0.01, 2.0]])


@pytest.mark.parametrize("lo, hi, scale, msg", [(2.0, 1.0, "linear", "inverted"), (1.0, 1.0, "linear", "inverted"),
                                                (0.0, 1.0, "log", "low > 0"), (0.1, 1.0, "cubic", "scale")])
def test_bad_bounds_raise_config_error(lo, hi, scale, msg):
    with pytest.raises(ConfigError, match=msg):
        Param("lambda_a", lo, hi, scale)


def test_override_bounds_and_unknown_names():
    sp = GainSpace.from_controller("thesis", bounds={"lambda_a": (0.05, 1.0)}, only=["lambda_a", "k_ratio"])
    assert sp.names == ("lambda_a", "k_ratio")
    assert sp.params[0].low == 0.05 and sp.params[0].scale == "log"
    with pytest.raises(ConfigError, match="inverted"):
        GainSpace.from_controller("thesis", bounds={"lambda_a": (3.0, 0.1)})
    with pytest.raises(ConfigError, match="does not tune"):
        GainSpace.from_controller("thesis", bounds={"k1": (0.1, 1.0)})
    with pytest.raises(ConfigError, match="unknown controller"):
        GainSpace.from_controller("thesys")


def test_check_names_parameter_and_row():
    sp = GainSpace.from_controller("thesis")
    bad = 3.0 * sp.params[1].high
    with pytest.raises(ConfigError, match=rf"lambda_a={bad!r} \(row 1\)"):
        sp.check([[0.075, 0.15, 0.016], [0.075, bad, 0.016]])


def test_batched_policy_rows_equal_single_policies():
    sp = GainSpace.from_controller("thesis")
    rng = np.random.default_rng(3)
    u = rng.uniform(size=(3, 3))
    obs = np.zeros((6, 11))
    obs[:, 0] = 2.0
    obs[:, 1] = rng.normal(0, 0.3, 6)
    obs[:, 2], obs[:, 3] = 2.5, obs[:, 1] * 1.3
    obs[:, 4], obs[:, 5] = 3.0, obs[:, 1] * 1.7
    obs[:, 6], obs[:, 8], obs[:, 9], obs[:, 10] = 1.4, 1.5, 1, 1
    batched = sp.make_policy(u, repeat=2).act(obs)
    for p, g in enumerate(sp.as_dicts(u)):
        single = agents.make("thesis", **g).act(obs[2 * p:2 * p + 2])
        np.testing.assert_allclose(batched[2 * p:2 * p + 2], single, rtol=0, atol=1e-12)
    kw = sp.gain_kwargs(u, repeat=2)
    assert all(v.shape == (6,) for v in kw.values())


def test_every_builtin_controller_with_tunables_builds_a_space():
    for name in agents.controller_names():   # registered RL agents (ppo, ppo-pixels, ...): no gains
        cls = agents.get_class(name)
        if cls.tunable():
            sp = GainSpace.from_controller(name)
            assert 0.0 <= sp.default_unit().min() and sp.default_unit().max() <= 1.0
