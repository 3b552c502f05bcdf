"""The compiled controller path (agents.fastpath): same results as the numpy laws and the cvxpy solvers."""

from __future__ import annotations

import numpy as np
import pytest

import agents
from agents import base, fastpath
from lanenav_gym.errors import ConfigError

ANALYTIC = [
    ("thesis", {}),
    ("thesis", {"target_heading": "tangent", "lambda_a": 2.0, "k_ratio": 0.05}),
    ("thesis-as-printed", {}),
    ("thesis-as-printed", {"dt": 0.05, "k1": 2.0}),
    ("huang2009", {}),
    ("huang2009-as-printed", {}),
    ("pure-pursuit", {}),
    ("pure-pursuit", {"lookahead_offset": 0.4, "a_lat_max": 0.5}),
    ("stanley", {"k": 3.0}),
    ("samson", {"blind_fallback": False}),
]


def _random_obs(rng: np.random.Generator, n: int) -> np.ndarray:
    """Points A, B, C around lines / circles in the robot frame, noisy, with blind and degenerate rows."""
    e = rng.uniform(-1.5, 1.5, n)
    h = rng.uniform(-1.0, 1.0, n)
    k = rng.uniform(-0.5, 0.5, n)
    o = np.zeros((n, 11))
    for i, d in enumerate((2.0, 2.5, 3.0)):
        o[:, 2 * i] = d * np.cos(h) + rng.normal(0, 0.3, n)
        o[:, 2 * i + 1] = -e + d * np.sin(h) + 0.5 * k * d * d + rng.normal(0, 0.1, n)
    o[:, 6] = rng.uniform(0.0, 2.5, n)
    o[:, 7] = rng.uniform(-0.6, 0.6, n)
    o[:, 8] = rng.choice([0.5, 1.5, 2.0, 2.5], n)
    o[:, 9:] = rng.random((n, 2)) > 0.1
    o[:3, :6] = 0.0  # all points at the robot
    o[3, 2:6] = o[3, 0:2].tolist() * 2  # A = B = C
    o[4, :6] = [2.0, 0.0, 2.5, 0.0, 3.0, 0.0]  # straight ahead
    o[5, 0] = 1e9  # clipped by the sanitisation
    return o


def test_limits_match_base():
    assert (fastpath.POS_LIMIT, fastpath.SPEED_LIMIT) == (base.POS_LIMIT, base.SPEED_LIMIT)


def _numpy(pol):
    pol.compiled = False  # the reference: the numpy laws (Policy._control)
    return pol


@pytest.mark.parametrize("name,kw", ANALYTIC)
def test_compiled_path_equals_numpy_path(name, kw):
    """Rows one by one, small batches and one batch (compiled) against the numpy laws on the batch."""
    pol = agents.make(name, **kw)
    assert pol.compiled
    obs = _random_obs(np.random.default_rng(11), 200)
    obs[6, 3] = np.nan
    obs[7, 8] = np.nan
    obs[8, 7] = np.inf
    ref = _numpy(agents.make(name, **kw)).act(obs)
    batch = pol.act(obs)
    rows = np.stack([pol.act(o) for o in obs])
    small = np.concatenate([pol.act(obs[i : i + 20]) for i in range(0, 200, 20)])
    assert np.isnan(ref[6:9]).all() and np.isfinite(ref[9:]).all()  # NaN or inf in: NaN out
    for got in (batch, rows, small):
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
        finite = np.isfinite(ref)
        np.testing.assert_array_max_ulp(got[finite], ref[finite], maxulp=1)
    np.testing.assert_array_equal(rows, batch)  # one kernel: exactly the same
    # float32 observations (what the env returns) take the same path
    o32 = obs[20].astype(np.float32)
    np.testing.assert_array_equal(pol.act(o32), pol.act(o32.astype(np.float64)[None].repeat(3, 0))[1])


@pytest.mark.parametrize("name", ["thesis", "pure-pursuit", "stanley"])
def test_gain_populations_compiled_equal_numpy(name):
    rng = np.random.default_rng(3)
    obs = _random_obs(rng, 64)
    gains = {k: (lo + (hi - lo) * rng.random(64)) for k, (lo, hi, _) in agents.tunable(name).items()}
    pop = agents.make(name, **gains)
    ref = _numpy(agents.make(name, **gains)).act(obs)
    np.testing.assert_array_max_ulp(pop.act(obs), ref, maxulp=1)
    one = np.stack([agents.make(name, **{k: float(v[i]) for k, v in gains.items()}).act(obs[i])
                    for i in range(64)])
    np.testing.assert_array_equal(one, pop.act(obs))
    with pytest.raises(ValueError, match="batch size 64"):
        pop.act(obs[:3])


def test_schedule_compiled_equals_numpy():
    from agents.schedule import Schedule

    sched = Schedule(speeds=(1.0, 2.5), gains={"lambda_a": (0.5, 3.0), "k_ratio": (0.01, 0.2)})
    obs = _random_obs(np.random.default_rng(4), 50)
    ref = _numpy(agents.make("thesis", schedule=sched)).act(obs)
    np.testing.assert_array_max_ulp(agents.make("thesis", schedule=sched).act(obs), ref, maxulp=1)


# ------------------------------------------------------------------------------------------- QPs
@pytest.fixture
def cvxpy():
    return pytest.importorskip("cvxpy")


def _gain_population(name: str, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    out = {}
    for k, (lo, hi, scale) in agents.tunable(name).items():
        u = rng.random(n)
        out[k] = lo * (hi / lo) ** u if scale == "log" else lo + (hi - lo) * u
    return out


@pytest.mark.parametrize("name", ["mpc", "clf-qp"])
@pytest.mark.parametrize("reference", ["cvxpy", "CLARABEL"])
def test_compiled_qp_equals_cvxpy(cvxpy, name, reference):
    """300 random states (half with a random gain population), many with active bounds."""
    rng = np.random.default_rng(5 if reference == "cvxpy" else 6)
    obs = _random_obs(rng, 300)
    obs[:, 9:] = 1.0
    gains = _gain_population(name, rng, 150)
    for sl, kw in ((slice(0, 150), {}), (slice(150, 300), gains)):
        fast = agents.make(name, **kw)
        ref = agents.make(name, solver=reference, **kw)
        a, b = fast.act(obs[sl]), ref.act(obs[sl])
        assert ref.solve_stats()["failures"] == 0 and fast.solve_stats()["failures"] == 0
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-4)
    w_max = fast.saturation.omega_max
    active = np.abs(a[:, 1]) > w_max - 1e-6
    assert 0.1 < active.mean() < 0.9  # both regimes are exercised


def test_mpc_horizon_and_model_step_options(cvxpy):
    obs = _random_obs(np.random.default_rng(8), 40)
    for kw in ({"horizon": 5, "dt_model": 0.2}, {"horizon": 60, "dt_model": 0.05, "omega_max": 1.0}):
        fast, ref = agents.make("mpc", **kw), agents.make("mpc", solver="cvxpy", **kw)
        np.testing.assert_allclose(fast.act(obs), ref.act(obs), rtol=0, atol=1e-4)
    # the horizon changes the answer (so the option reaches the solver)
    assert not np.allclose(agents.make("mpc", horizon=3).act(obs), agents.make("mpc").act(obs), atol=1e-3)


@pytest.mark.parametrize("name", ["mpc", "clf-qp"])
@pytest.mark.parametrize("solver", ["fast", "cvxpy"])
def test_qp_nan_rows_and_batch_equals_single(cvxpy, name, solver):
    pol = agents.make(name, solver=solver)
    obs = _random_obs(np.random.default_rng(9), 12)
    obs[1, 2] = np.nan
    obs[2, 7] = np.inf
    obs[3, 6] = -np.inf  # an entry the law does not even use
    obs[4, :] = np.nan
    obs[4, 9:] = 0.0  # blind and NaN: still NaN
    batch = pol.act(obs)
    rows = np.stack([pol.act(o) for o in obs])
    assert np.isnan(batch[1:5]).all() and np.isfinite(np.delete(batch, [1, 2, 3, 4], 0)).all()
    if solver == "fast":
        np.testing.assert_array_equal(batch, rows)
    else:
        np.testing.assert_allclose(batch, rows, rtol=0, atol=1e-6)


def test_box_qp_kkt_on_random_problems():
    rng = np.random.default_rng(2)
    for n in (1, 3, 20, 40):
        for _ in range(25):
            m = rng.normal(size=(n, n))
            P = m @ m.T + 0.05 * np.eye(n)
            c = rng.normal(0, 5, n)
            lo = -rng.uniform(0.0, 1.0, n)
            hi = rng.uniform(0.0, 1.0, n)
            x = np.empty(n)
            assert fastpath.box_qp(P, c, lo, hi, x) >= 0
            g = P @ x + c
            assert np.all(x >= lo) and np.all(x <= hi)
            # KKT: zero gradient on free variables, outward gradient on active bounds
            free = (x > lo) & (x < hi)
            assert np.abs(g[free]).max(initial=0.0) < 1e-8 * (1 + np.abs(c).max())
            assert np.all(g[x == lo] >= -1e-8) and np.all(g[x == hi] <= 1e-8)


def test_solver_option_and_stats(cvxpy):
    pol = agents.make("mpc")
    assert pol.solver == "fast"
    pol.act(_random_obs(np.random.default_rng(1), 7))
    st = pol.solve_stats()
    assert st["solves"] == 7 and st["failures"] == 0 and st["median_ms"] > 0
    assert agents.make("clf-qp", solver="clarabel").solver == "CLARABEL"
    with pytest.raises(ConfigError, match="no-such-solver"):
        agents.make("mpc", solver="no-such-solver")


def test_a_subclass_that_changes_the_law_is_not_compiled():
    from agents.lyapunov import ThesisPolicy

    class Doubled(ThesisPolicy):
        def _control(self, obs, gains, sat):
            v, w = super()._control(obs, gains, sat)
            return v, 2.0 * w

    o = np.array([2.0, 0.1, 2.5, 0.15, 3.0, 0.22, 1.5, 0.0, 1.5, 1, 1])
    w = agents.make("thesis", omega_max=5.0).act(o)[1]
    assert Doubled(omega_max=5.0).act(o)[1] == pytest.approx(2.0 * w, rel=1e-12)


def test_qp_with_a_gain_schedule_matches_cvxpy_and_tolerates_nan_rows(cvxpy):
    from agents.schedule import Schedule

    sched = Schedule(speeds=(1.0, 2.5), gains={"q_y": (2.0, 40.0), "r_dw": (1.0, 20.0)})
    obs = _random_obs(np.random.default_rng(12), 30)
    fast = agents.make("mpc", schedule=sched)
    np.testing.assert_allclose(fast.act(obs), agents.make("mpc", schedule=sched, solver="cvxpy").act(obs),
                               rtol=0, atol=1e-4)
    obs[3, 8] = np.nan  # no target speed to schedule on: NaN action, no error
    out = fast.act(obs)
    assert np.isnan(out[3]).all() and np.isfinite(np.delete(out, 3, 0)).all()


def test_mpc_active_set_converges_on_hard_populations(cvxpy):
    """Long horizon, random gains, far-off states (many active bounds): every QP converges."""
    rng = np.random.default_rng(0)
    obs = _random_obs(rng, 2000)
    obs[:, :6] *= rng.choice([1.0, 0.1, 10.0], (2000, 1))
    obs[:, 9:] = 1.0
    gains = _gain_population("mpc", rng, 2000)
    pol = agents.make("mpc", horizon=60, **gains)
    out = pol.act(obs)
    assert pol.solve_stats()["failures"] == 0 and np.isfinite(out).all()
    sub = slice(0, 40)
    ref = agents.make("mpc", horizon=60, solver="cvxpy", **{k: v[sub] for k, v in gains.items()})
    np.testing.assert_allclose(out[sub], ref.act(obs[sub]), rtol=0, atol=1e-4)
