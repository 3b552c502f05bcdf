"""The ``mpc`` controller's robot model (agents.convex.MpcPolicy, agents.fastpath.mpc_model): the yaw-rate lag
in the prediction, the latency compensation of the targets, its options and the agreement of both solvers."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
from agents import fastpath
from agents.convex import RobotModel
from lanenav_gym.errors import ConfigError
from lanenav_gym.sim import SimConfig

FIELD = SimConfig(profile="field")


def _lap(robot_model, seed=0, v=2.0):
    from lanenav_gym.sim.rollout import run_episodes

    cfg = SimConfig(track="ai-formula", target_speed=v, profile="field")
    pol = agents.make("mpc", dt=cfg.dt, robot_model=robot_model)
    return run_episodes(pol, cfg, num=1, seed=seed).metrics[0], pol


def test_robot_model_beats_the_kinematic_model_on_a_field_lap():
    """Under the field profile (10 Hz control, targets every 0.32 s with 0.34 s latency, 0.36 s yaw lag) the
    kinematic MPC swings from edge to edge and leaves the road at 2.0 m/s; the robot model completes the lap.
    Errors of the measured pose: in preset mode the robot follows the GNSS/INS estimate, whose wandering offset
    (the same for both, common seed) is in the true-pose error but is not the controller's doing."""
    plain, p0 = _lap(False)
    model, p1 = _lap("auto")
    assert p0.model is None and p1.model is not None   # "auto" took the field robot from the episode loop
    assert model["lap_completed"] and not model.get("off_road")
    assert model["mae_lateral_m"] < 0.25
    assert (not plain["lap_completed"]) or plain["mae_lateral_m"] > 3 * model["mae_lateral_m"]


def test_model_step_is_the_exact_discretisation():
    """mpc_model against a fine Euler integration of e_y' = v e_psi, e_psi' = w - kappa v, w' = (u - w)/tau,
    and with tau = 0 the kinematic step of the plain MPC."""
    v, h, tau, kv = 1.7, 0.1, 0.36, 0.05
    a_yp, a_yw, b_y, a_pw, b_p, a_ww, b_w = fastpath.mpc_model(v, h, tau)
    ey, ep, w, u = 0.3, -0.1, 0.2, -0.25
    pred = (ey + a_yp * ep + a_yw * w + b_y * u - 0.5 * v * h * h * kv,
            ep + a_pw * w + b_p * u - h * kv, a_ww * w + b_w * u)
    n = 200000
    s = h / n
    y, p, r = ey, ep, w
    for _ in range(n):
        y, p, r = y + s * v * p, p + s * (r - kv), r + s * (u - r) / tau
    np.testing.assert_allclose(pred, (y, p, r), rtol=0, atol=1e-6)
    assert fastpath.mpc_model(v, h, 0.0) == (v * h, 0.0, 0.5 * v * h * h, 0.0, h, 0.0, 1.0)
    small = fastpath.mpc_model(v, h, 1e-9)
    np.testing.assert_allclose(small, fastpath.mpc_model(v, h, 0.0), rtol=0, atol=1e-8)


def test_latency_compensation_moves_the_targets_by_the_motion_since_the_capture():
    """Straight driving, no lag: the targets move back by v (latency + command latency); a held turn command
    rotates them by u (latency + command latency)."""
    m = dict(yaw_time_constant_s=0.0, target_latency_s=0.3, target_period_s=0.0, command_latency_s=0.1)
    pol = agents.make("mpc", dt=0.1, **m)
    o = np.array([[2.0, 0.0, 2.5, 0.0, 3.0, 0.0, 1.0, 0.0, 1.5, 1.0, 1.0]])
    pred = pol.predict_observation(o.copy())
    np.testing.assert_allclose(pred[0, [0, 2, 4]], [1.6, 2.1, 2.6], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred[0, [1, 3, 5]], 0.0, atol=1e-12)
    pol = agents.make("mpc", dt=0.1, **m)
    pol._init_state(1)
    pol._hist_u[:] = 0.2   # the same turn command sent at every earlier call
    pol._steps[:] = 10
    pol._hist_v[:] = 1.0
    pred = pol.predict_observation(o.copy())
    dphi = math.atan2(pred[0, 5] - pred[0, 3], pred[0, 4] - pred[0, 2])
    assert dphi == pytest.approx(-0.2 * 0.4, abs=1e-12)   # the line A-C turned by -u (0.3 + 0.1) s
    assert pred[0, 7] == pytest.approx(0.2)


def test_auto_follows_the_bound_simulation_and_options_override():
    pol = agents.make("mpc")
    assert pol.model is None                       # nothing known: the kinematic model
    pol.bind(SimConfig(profile="ideal"))
    assert pol.model is None                       # no lag, no delay
    pol.bind(FIELD)
    m = pol.model
    assert m.yaw_time_constant_s == FIELD.robot.yaw_time_constant_s
    assert m.target_latency_s == pytest.approx(0.34) and m.target_period_s == pytest.approx(0.32)
    assert m.command_latency_s == pytest.approx(0.02) and m.control_period_s == FIELD.dt
    assert agents.make("mpc", yaw_time_constant_s=0.5).model.yaw_time_constant_s == 0.5
    off = agents.make("mpc", robot_model=False)
    off.bind(FIELD)
    assert off.model is None
    forced = agents.make("mpc", robot_model=True)  # the default profile's robot without a bound simulation
    assert forced.model == RobotModel.of_config(SimConfig())
    own = agents.make("mpc", target_latency_s=0.1)
    own.bind(FIELD)
    assert own.model.target_latency_s == 0.1 and own.model.yaw_time_constant_s == m.yaw_time_constant_s


@pytest.mark.parametrize("bad,match", [
    ({"robot_model": "yes"}, "robot_model.*'yes'"),
    ({"yaw_time_constant_s": -0.1}, "yaw_time_constant_s.*-0.1"),
    ({"target_latency_s": float("nan")}, "target_latency_s.*nan"),
    ({"target_period_s": "0.3"}, "target_period_s"),
    ({"command_latency_s": 9.0}, "command_latency_s.*9"),
])
def test_robot_model_options_validate(bad, match):
    with pytest.raises(ConfigError, match=match):
        agents.make("mpc", **bad)


def _field_obs(rng, n, steps):
    """A sequence of observations of n rows near a lane, targets held for 3 or 4 calls (field timing)."""
    out = []
    o = np.zeros((n, 11))
    for k in range(steps):
        if k % 3 == 0 or k == 0:
            e, h, kap = rng.uniform(-0.8, 0.8, n), rng.uniform(-0.4, 0.4, n), rng.uniform(-0.08, 0.08, n)
            for i, d in enumerate((2.0, 2.5, 3.0)):
                o[:, 2 * i] = d * np.cos(h)
                o[:, 2 * i + 1] = -e + d * np.sin(h) + 0.5 * kap * d * d
        o[:, 6] = rng.uniform(0.0, 2.2, n)
        o[:, 7] = rng.uniform(-0.4, 0.4, n)
        o[:, 8] = rng.choice([1.5, 2.0, 2.5], n)
        o[:, 9:] = 1.0
        out.append(o.copy())
    return out


@pytest.mark.parametrize("population", [False, True])
def test_fast_path_and_cvxpy_agree_with_the_robot_model(population):
    pytest.importorskip("cvxpy")
    rng = np.random.default_rng(21)
    n = 12
    kw = {}
    if population:
        kw = {k: lo * (hi / lo) ** rng.random(n) for k, (lo, hi, _) in agents.tunable("mpc").items()}
    fast, ref = agents.make("mpc", dt=0.1, **kw), agents.make("mpc", dt=0.1, solver="cvxpy", **kw)
    for p in (fast, ref):
        p.bind(FIELD)
    active = 0
    for o in _field_obs(rng, n, 8):
        a, b = fast.act(o), ref.act(o)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-4)
        active += int((np.abs(a[:, 1]) > 0.4 - 1e-6).sum())
    assert fast.solve_stats()["failures"] == 0 and ref.solve_stats()["failures"] == 0
    assert 0 < active < 8 * n   # bounds active in some rows, not all


def test_state_is_per_row_and_reset_forgets_it():
    rng = np.random.default_rng(4)
    seq = _field_obs(rng, 4, 6)
    batch = agents.make("mpc", dt=0.1)
    batch.bind(FIELD)
    rows = [agents.make("mpc", dt=0.1) for _ in range(4)]
    for r in rows:
        r.bind(FIELD)
    for o in seq:
        got = batch.act(o)
        one = np.stack([r.act(o[i]) for i, r in enumerate(rows)])
        np.testing.assert_array_equal(got, one)   # a batch of N = N batches of one
    mask = np.array([True, False, True, False])
    batch.reset(mask)
    fresh = agents.make("mpc", dt=0.1)
    fresh.bind(FIELD)
    o = seq[0]
    np.testing.assert_array_equal(batch.act(o)[mask], fresh.act(o[mask]))


def test_time_lost_reference_lap_keeps_the_filter():
    """The obstacle-free lap of a filtered cell has a world without objects (the filter runs in it as in
    the cell); an unfiltered cell's has no world."""
    from lanenav_gym.metrics.obstacles import free_config
    from lanenav_gym.sim.core import BatchSim

    cfg = SimConfig(track="ai-formula", target_speed=2.0, obstacles="cones", v_min=0.0)
    assert free_config(cfg, None).obstacles is None and free_config(cfg, "none").obstacles is None
    free = free_config(cfg, "cbf")
    assert free.obstacles is not None and len(free.obstacles.objects) == 0
    sim = BatchSim(free, 2)
    sim.reset()
    assert sim.world is not None and not (sim.world.obstacles[..., 6] > 0.5).any()
    assert free.v_min == 0.0 and free.target_speed == 2.0
    base = free_config(cfg, None)   # reproduce --obstacles passes its config without objects
    assert free_config(base, "cbf").obstacles is not None and free_config(base, "none").obstacles is None
