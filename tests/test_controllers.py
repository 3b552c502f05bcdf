"""Controllers: Lyapunov identities, safety (hypothesis), batching, geometry, closed loop on a line and a
circle (a tiny unicycle loop; no simulator needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import agents
from agents.base import OBS_SIZE
from agents.gains import HuangGains, HuangPrintedGains, ThesisGains, ThesisPrintedGains
from agents.geometry import omega_t_physical, omega_t_printed, path_estimate, point_on_estimate
from agents.lyapunov import (
    huang_omega,
    huang_printed_omega,
    polar_state,
    speed_law,
    thesis_omega,
    thesis_printed_omega,
)
from agents.saturation import Saturation
from agents.schedule import Schedule
from lanenav_gym.errors import ConfigError

FAST = [n for n in agents.names() if n not in ("clf-qp", "mpc")]
CONVEX = ["clf-qp", "mpc"]
LOOKAHEAD = (2.0, 2.5, 3.0)

# ------------------------------------------------------------------------------------- geometry helpers


def _line_points(pose: np.ndarray) -> np.ndarray:
    """Robot-frame points where the line y = 0 (direction +x) crosses x_robot = d. pose (N, 3)."""
    x, y, phi = pose.T
    pts = []
    for d in LOOKAHEAD:
        t = -(y + d * np.sin(phi)) / np.cos(phi)  # lateral coordinate of the crossing
        pts.append(np.stack([np.full_like(t, d), t], -1))
    return np.stack(pts, 1)


def _circle_points(pose: np.ndarray, R: float) -> np.ndarray:
    """Robot-frame points where the circle |p| = R crosses x_robot = d (the crossing nearer the robot)."""
    x, y, phi = pose.T
    h = np.stack([np.cos(phi), np.sin(phi)], -1)
    n = np.stack([-np.sin(phi), np.cos(phi)], -1)
    p = np.stack([x, y], -1)
    pts = []
    for d in LOOKAHEAD:
        q = p + d * h
        qn = np.sum(q * n, -1)
        disc = qn**2 - np.sum(q * q, -1) + R * R
        assert np.all(disc >= 0), "lookahead line misses the circle"
        r = np.sqrt(disc)
        t1, t2 = -qn + r, -qn - r
        t = np.where(np.abs(t1) < np.abs(t2), t1, t2)
        pts.append(np.stack([np.full_like(t, d), t], -1))
    return np.stack(pts, 1)


def _obs(points: np.ndarray, v_t: float, v: np.ndarray | float = 1.5, omega: np.ndarray | float = 0.0):
    n = points.shape[0]
    o = np.zeros((n, OBS_SIZE), np.float32)
    o[:, :6] = points.reshape(n, 6)
    o[:, 6] = v
    o[:, 7] = omega
    o[:, 8] = v_t
    o[:, 9:] = 1.0
    return o


def line_obs(e: np.ndarray, psi: np.ndarray, v_t: float = 1.5) -> np.ndarray:
    """Observation of a robot at lateral offset e (left +) with heading error psi on the line y = 0."""
    e, psi = np.broadcast_arrays(np.atleast_1d(e).astype(float), np.atleast_1d(psi).astype(float))
    pose = np.stack([np.zeros_like(e), e, psi], -1)
    return _obs(_line_points(pose), v_t)


def circle_obs(e: np.ndarray, psi: np.ndarray, R: float = 20.0, v_t: float = 1.5) -> np.ndarray:
    """Robot at signed offset e (left +, i.e. inside) and heading error psi on the CCW circle of radius R."""
    e, psi = np.broadcast_arrays(np.atleast_1d(e).astype(float), np.atleast_1d(psi).astype(float))
    pose = np.stack([R - e, np.zeros_like(e), np.pi / 2 + psi], -1)
    return _obs(_circle_points(pose, R), v_t)


def closed_loop(policy, path: str, e0, psi0, v_t=1.5, T=60.0, dt=0.02, R=20.0):
    """Exact-arc unicycle loop (actions applied directly); returns the signed lateral error history (K, N)."""
    e0, psi0 = np.broadcast_arrays(np.asarray(e0, float), np.asarray(psi0, float))
    if path == "line":
        pose = np.stack([np.zeros_like(e0), e0, psi0], -1)
    else:
        pose = np.stack([R - e0, np.zeros_like(e0), np.pi / 2 + psi0], -1)
    v = np.zeros_like(e0)
    w = np.zeros_like(e0)
    hist = []
    for _ in range(int(T / dt)):
        pts = _line_points(pose) if path == "line" else _circle_points(pose, R)
        a = policy.act(_obs(pts, v_t, v, w))
        v, w = a[:, 0], a[:, 1]
        x, y, phi = pose.T
        small = np.abs(w) < 1e-9
        ws = np.where(small, 1.0, w)
        nx = np.where(small, x + v * dt * np.cos(phi), x + v / ws * (np.sin(phi + w * dt) - np.sin(phi)))
        ny = np.where(small, y + v * dt * np.sin(phi), y - v / ws * (np.cos(phi + w * dt) - np.cos(phi)))
        pose = np.stack([nx, ny, phi + w * dt], -1)
        hist.append(pose[:, 1] if path == "line" else R - np.hypot(pose[:, 0], pose[:, 1]))
    return np.asarray(hist)


# ------------------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("e", [-1.0, -0.3, 0.0, 0.4, 1.2])
@pytest.mark.parametrize("psi", [-0.4, 0.0, 0.25])
def test_path_estimate_exact_on_line_and_circle(e, psi):
    est = path_estimate(*line_obs(e, psi)[:, :6].astype(np.float64).T)
    assert est.e_y[0] == pytest.approx(e, abs=1e-5)
    assert est.e_psi[0] == pytest.approx(psi, abs=1e-5)
    assert est.kappa[0] == pytest.approx(0.0, abs=1e-5)
    for R, sgn in ((20.0, 1.0), (8.0, 1.0)):
        est = path_estimate(*circle_obs(e, psi, R=R)[:, :6].astype(np.float64).T)
        assert est.kappa[0] == pytest.approx(sgn / R, rel=1e-4)
        assert est.e_y[0] == pytest.approx(e, abs=1e-4)
        assert est.e_psi[0] == pytest.approx(psi, abs=1e-4)


def test_path_estimate_clockwise_circle_and_point_on_estimate():
    # mirror the CCW circle (y -> -y): curvature -1/R, e_y and e_psi flip sign
    o = circle_obs(0.3, 0.1, R=15.0).astype(np.float64)
    o[:, 1:6:2] *= -1.0
    est = path_estimate(*o[:, :6].T)
    assert est.kappa[0] == pytest.approx(-1 / 15.0, rel=1e-4)
    assert est.e_y[0] == pytest.approx(-0.3, abs=1e-4)
    assert est.e_psi[0] == pytest.approx(-0.1, abs=1e-4)
    # moving 0.5 m along the estimated circle from A lands on B (B is 0.5 m of x further on a gentle arc)
    o = circle_obs(0.0, 0.0, R=15.0).astype(np.float64)
    est = path_estimate(*o[:, :6].T)
    ab = np.hypot(o[0, 2] - o[0, 0], o[0, 3] - o[0, 1])
    s_ab = 2 * 15.0 * np.arcsin(ab / 30.0)
    gx, gy = point_on_estimate(est, o[:, 0], o[:, 1], s_ab)
    assert gx[0] == pytest.approx(o[0, 2], abs=1e-6) and gy[0] == pytest.approx(o[0, 3], abs=1e-6)


def test_omega_t_units_on_circle():
    """Printed /dt estimate is ~16.7x too large on R = 20 at v_t = 1.5 (controllers.md 3.1)."""
    o = circle_obs(0.0, 0.0, R=20.0).astype(np.float64)
    pts = o[:, :6].T
    phys = omega_t_physical(*pts, 1.5)[0]
    printed = omega_t_printed(*pts, 0.02)[0]
    assert phys == pytest.approx(1.5 / 20.0, rel=2e-3)
    assert printed == pytest.approx(1.25, rel=0.02)


# ------------------------------------------------------------------------------------- laws


def test_regression_table_alpha_to_zero():
    """controllers.md section 2 table (rho = 2, v_t = 1.5, beta = 0.05, omega_t = 0.075)."""
    rho, b, vt, wt = 2.0, 0.05, 1.5, 0.075
    expect = {  # alpha: (thesis literal, thesis regularised, huang literal, huang regularised)
        1e-1: (0.0526, 0.0591, 0.0441, 0.0447),
        1e-2: (-0.0309, -0.0294, -0.549, -0.132),
        1e-4: (-0.337, -0.0374, -56.2, -0.0388),
        0.0: (-3.0e7, -0.0375, -5.62e9, -0.0375),
    }
    for a, (tl, tr, hl, hr) in expect.items():
        v = speed_law(rho, a, b, vt, 0.075)
        assert thesis_printed_omega(rho, a, b, v, vt, wt, ThesisPrintedGains()) == pytest.approx(tl, rel=3e-3)
        assert thesis_omega(rho, a, b, v, vt, wt, ThesisGains()) == pytest.approx(tr, abs=1e-4)
        assert huang_printed_omega(rho, a, b, v, vt, wt, HuangPrintedGains()) == pytest.approx(hl, rel=3e-3)
        assert huang_omega(rho, a, b, v, vt, wt, HuangGains()) == pytest.approx(hr, abs=2e-4)


def _random_states(rng, n):
    rho = rng.uniform(0.5, 5.0, n)
    alpha = rng.uniform(-1.3, 1.3, n)
    alpha = np.where(np.abs(np.sin(alpha)) < 0.05, 0.3, alpha)  # away from the singularity
    beta = rng.uniform(-1.2, 1.2, n)
    v_t = rng.uniform(0.5, 3.0, n)
    omega_t = rng.uniform(-1.0, 1.0, n)
    return rho, alpha, beta, v_t, omega_t


def _v2_dot(alpha, beta, rho, v, v_t, omega, omega_t, k1, k2):
    """V2' along the kinematics of controllers.md section 0: alpha' = T - omega, beta' = T - omega_t."""
    t = (v * np.sin(alpha) - v_t * np.sin(beta)) / rho
    return np.sin(alpha) / k1 * (t - omega) + np.sin(beta) / k2 * (t - omega_t)


def test_thesis_law_gives_designed_v2_dot():
    rng = np.random.default_rng(0)
    rho, a, b, vt, wt = _random_states(rng, 2000)
    sat = Saturation(v_min=-100.0, v_max_offset=100.0, omega_max=1e6)  # wide: nothing clipped
    g = ThesisGains(eps=1e-7, rho_min=0.01)
    v = sat.clip_v(speed_law(rho, a, b, vt, g.lambda_v), vt)
    w = thesis_omega(rho, a, b, v, vt, wt, g)
    assert np.all(np.abs(w) < 1e6)
    v2d = _v2_dot(a, b, rho, v, vt, w, wt, g.k1, g.k2)
    target = -g.lambda_a * np.sin(a) ** 2 / g.k1
    np.testing.assert_allclose(v2d, target, rtol=1e-7, atol=1e-9)
    # with the default eps the residual is exactly eps^2/(sin^2 a + eps^2) sin b beta'/k2
    g = ThesisGains()
    w = thesis_omega(rho, a, b, v, vt, wt, g)
    beta_dot = (v * np.sin(a) - vt * np.sin(b)) / rho - wt
    resid = g.eps**2 / (np.sin(a) ** 2 + g.eps**2) * np.sin(b) * beta_dot / g.k2
    v2d = _v2_dot(a, b, rho, v, vt, w, wt, g.k1, g.k2)
    np.testing.assert_allclose(v2d, target + resid, rtol=1e-9, atol=1e-12)
    # ... and a saturated speed inside T keeps the identity (v is whatever the saturation returns)
    sat_tight = Saturation()
    v_s = sat_tight.clip_v(speed_law(rho, a, b, vt, g.lambda_v), vt)
    w_s = thesis_omega(rho, a, b, v_s, vt, wt, ThesisGains(eps=1e-7, rho_min=0.01))
    np.testing.assert_allclose(_v2_dot(a, b, rho, v_s, vt, w_s, wt, g.k1, g.k2), target, rtol=1e-7, atol=1e-9)


def test_thesis_as_printed_does_not_give_designed_v2_dot():
    rng = np.random.default_rng(1)
    rho, a, b, vt, wt = _random_states(rng, 2000)
    g = ThesisPrintedGains()
    v = speed_law(rho, a, b, vt, g.lambda_v)  # the printed law substitutes the unsaturated eq. 4.25
    w = thesis_printed_omega(rho, a, b, v, vt, wt, g)
    v2d = _v2_dot(a, b, rho, v, vt, w, wt, g.k1, g.k2)
    target = -g.lambda_a * np.sin(a) ** 2 / g.k1
    # the closed form of controllers.md 1.1
    s = np.sin(a) / g.k1 + np.sin(b) / g.k2
    lit = target + (1 - s / rho) * (g.lambda_v * s * np.sin(a) * np.cos(a) - wt * np.sin(b) / g.k2)
    np.testing.assert_allclose(v2d, lit, rtol=1e-8, atol=1e-10)
    err = np.abs(v2d - target)
    assert np.median(err) > 1e-3
    assert np.mean(err > 1e-4 * (1 + np.abs(target))) > 0.9


def test_huang_regularised_v2_dot():
    rng = np.random.default_rng(2)
    rho, a, b, vt, wt = _random_states(rng, 1000)
    g = HuangGains(eps=1e-8, rho_min=0.01)
    v = speed_law(rho, a, b, vt, g.lambda_v)
    w = huang_omega(rho, a, b, v, vt, wt, g)
    t = (v * np.sin(a) - vt * np.sin(b)) / rho
    v2d = a * (t - w) + b * (t - wt)
    np.testing.assert_allclose(v2d, -g.lambda_a * a**2, rtol=1e-6, atol=1e-9)
    # the printed comparative law equals the simplest form away from a = 0 (it is self-consistent)
    wp = huang_printed_omega(rho, a, b, v, vt, wt, HuangPrintedGains())
    np.testing.assert_allclose(wp, w, rtol=1e-6, atol=1e-9)


def test_policy_wiring_v2_dot():
    """Through the Policy: the omega it returns satisfies the V2' identity for its own polar state."""
    rng = np.random.default_rng(3)
    n = 500
    obs = np.zeros((n, OBS_SIZE))
    ang = rng.uniform(-1.0, 1.0, n)
    ang = np.where(np.abs(ang) < 0.05, 0.2, ang)
    r = rng.uniform(1.0, 4.0, n)
    obs[:, 0], obs[:, 1] = r * np.cos(ang), r * np.sin(ang)
    head = ang + rng.uniform(-0.8, 0.8, n)
    for j, ds in enumerate((0.5, 1.0)):
        obs[:, 2 + 2 * j] = obs[:, 0] + ds * np.cos(head + 0.05 * j)
        obs[:, 3 + 2 * j] = obs[:, 1] + ds * np.sin(head + 0.05 * j)
    obs[:, 8] = rng.uniform(1.0, 2.5, n)
    obs[:, 9:] = 1
    pol = agents.make("thesis", eps=1e-7, omega_max=1e6, v_min=-50.0, v_max_offset=50.0)
    act = pol.act(obs)
    p = polar_state(obs)
    g = pol.gains
    v2d = _v2_dot(p["alpha"], p["beta"], p["rho"], act[:, 0], p["v_t"], act[:, 1], p["omega_t"], g.k1, g.k2)
    np.testing.assert_allclose(v2d, -g.lambda_a * np.sin(p["alpha"]) ** 2 / g.k1, rtol=1e-6, atol=1e-9)


# ------------------------------------------------------------------------------------- safety (hypothesis)

_coord = st.one_of(
    st.floats(-5.0, 5.0),
    st.floats(width=32, allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, 1e-30, -1e-30, 1e-12, 2.0, 2.5, 3.0, 1e6, -1e6]),
)
_speed = st.one_of(
    st.floats(-3.0, 5.0),
    st.floats(width=32, allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, 1.5, 2.0]),
)
_flag = st.sampled_from([0.0, 1.0])


@st.composite
def observations(draw):
    kind = draw(st.sampled_from(["free", "origin", "collinear", "alpha0", "same", "free"]))
    if kind == "free":
        pts = [draw(_coord) for _ in range(6)]
    elif kind == "origin":  # A at the robot: rho = 0
        pts = [0.0, 0.0] + [draw(_coord) for _ in range(4)]
    elif kind == "collinear":
        x0, y0, dx, dy = (draw(_coord) for _ in range(4))
        pts = [x0, y0, x0 + dx, y0 + dy, x0 + 2 * dx, y0 + 2 * dy]
    elif kind == "alpha0":  # A straight ahead, beta arbitrary
        pts = [draw(st.floats(0.0, 5.0)), 0.0] + [draw(_coord) for _ in range(4)]
    else:  # coincident points
        x0, y0 = draw(_coord), draw(_coord)
        pts = [x0, y0] * 3
    o = np.array(pts + [draw(_speed), draw(_speed), draw(_speed), draw(_flag), draw(_flag)], dtype=np.float64)
    return np.nan_to_num(o.astype(np.float32), posinf=3e38, neginf=-3e38)


def _check_bounds(pol, obs, act):
    v_t = np.clip(np.asarray(obs, np.float64)[..., 8], 0.0, 1e6)
    lo, hi = pol.saturation.v_bounds(v_t)
    assert np.all(np.isfinite(act)), (obs, act)
    assert np.all(act[..., 0] >= lo) and np.all(act[..., 0] <= hi), (obs, act)
    assert np.all(np.abs(act[..., 1]) <= pol.saturation.omega_max), (obs, act)


_FAST_POLICIES = {n: agents.make(n) for n in FAST}


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(observations())
def test_no_nan_and_within_bounds(obs):
    for pol in _FAST_POLICIES.values():
        _check_bounds(pol, obs, pol.act(obs))


@settings(max_examples=200, deadline=None)
@given(st.lists(observations(), min_size=1, max_size=6))
def test_no_nan_batched_custom_saturation(rows):
    obs = np.stack(rows)
    for n in ("thesis", "thesis-as-printed", "huang2009-as-printed", "pure-pursuit"):
        pol = agents.make(n, v_min=0.2, v_max_offset=0.5, omega_max=1.0, dt=0.01)
        _check_bounds(pol, obs, pol.act(obs))


@pytest.fixture(scope="module")
def convex_policies():
    pytest.importorskip("cvxpy")
    return {n: agents.make(n) for n in CONVEX}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(observations())
def test_convex_no_nan_and_within_bounds(convex_policies, obs):
    for pol in convex_policies.values():
        _check_bounds(pol, obs, pol.act(obs))


# ------------------------------------------------------------------------------------- batching


def _random_obs(rng, n):
    e = rng.uniform(-1.5, 1.5, n)
    psi = rng.uniform(-0.5, 0.5, n)
    o = np.concatenate([line_obs(e[: n // 2], psi[: n // 2]), circle_obs(e[n // 2 :], psi[n // 2 :], R=12.0)])
    o[:, 6] = rng.uniform(0, 2, n)
    o[:, 7] = rng.uniform(-0.4, 0.4, n)
    o[:, 8] = rng.uniform(1.0, 2.5, n)
    return o


@pytest.mark.parametrize("name", agents.names())
def test_batched_equals_per_row(name, request):
    pol = request.getfixturevalue("convex_policies")[name] if name in CONVEX else _FAST_POLICIES[name]
    rng = np.random.default_rng(4)
    obs = _random_obs(rng, 8 if name in CONVEX else 64)
    obs[0, 9:] = 0.0  # one blind row
    batch = pol.act(obs)
    rows = np.stack([pol.act(o) for o in obs])
    np.testing.assert_allclose(batch, rows, rtol=1e-6, atol=1e-6 if name in CONVEX else 1e-12)
    assert batch[0, 0] == pytest.approx(pol.saturation.v_min) and batch[0, 1] == 0.0


def _draw_tunable(rng, space, n):
    out = {}
    for k, (lo, hi, scale) in space.items():
        out[k] = np.exp(rng.uniform(np.log(lo), np.log(hi), n)) if scale == "log" else rng.uniform(lo, hi, n)
    return out


@pytest.mark.parametrize("name", agents.names())
def test_gain_arrays_equal_per_row_scalar_gains(name, request):
    if name in CONVEX:
        request.getfixturevalue("convex_policies")
    n = 4 if name in CONVEX else 32
    rng = np.random.default_rng(5)
    obs = _random_obs(rng, n)
    space = agents.tunable(name)
    assert space and all(lo < hi and sc in ("log", "linear") for lo, hi, sc in space.values())
    draws = _draw_tunable(rng, space, n)
    batched = agents.make(name, **draws).act(obs)
    rows = np.stack(
        [agents.make(name, **{k: float(v[i]) for k, v in draws.items()}).act(obs[i]) for i in range(n)]
    )
    np.testing.assert_allclose(batched, rows, rtol=1e-6, atol=1e-6 if name in CONVEX else 1e-12)


# ------------------------------------------------------------------------------------- steering direction


@pytest.mark.parametrize("name", agents.names())
def test_steers_toward_the_line_from_both_sides(name, request):
    pol = request.getfixturevalue("convex_policies")[name] if name in CONVEX else _FAST_POLICIES[name]
    w_left = pol.act(line_obs(0.5, 0.0))[0, 1]  # robot left of the line: turn right
    w_right = pol.act(line_obs(-0.5, 0.0))[0, 1]
    assert w_left < -1e-3 and w_right > 1e-3, (w_left, w_right)
    if name in ("pure-pursuit", "stanley", "samson", "mpc"):
        # on a circle: more right turn when outside... i.e. omega decreases with e (left/inside = +)
        w = pol.act(circle_obs(np.array([-0.5, 0.0, 0.5]), 0.0, R=20.0))[:, 1]
        assert w[0] > w[1] > w[2]
        on = circle_obs(0.0, 0.0, R=20.0)
        on[:, 7] = 1.5 / 20.0  # measured yaw rate of the steady turn (the MPC penalises changing it)
        assert pol.act(on)[0, 1] == pytest.approx(1.5 / 20.0, abs=2e-3)
    # heading error toward the left: turn right (on the line, e = 0)
    assert pol.act(line_obs(0.0, 0.2))[0, 1] < 0 < pol.act(line_obs(0.0, -0.2))[0, 1]


# ------------------------------------------------------------------------------------- closed loop


def test_thesis_closed_loop_line_and_circle():
    pol = agents.make("thesis")
    starts_e, starts_psi = np.array([0.0, 0.5, -1.0, 1.0]), np.array([0.0, 0.0, 0.0, -0.3])
    e = closed_loop(pol, "line", starts_e, starts_psi, v_t=2.0, T=60.0)
    assert np.all(np.abs(e[-500:]) < 0.02), np.abs(e[-1])
    e = closed_loop(pol, "circle", starts_e, starts_psi, v_t=1.5, T=60.0)
    tail = e[-500:]
    # converges to the biased circle equilibrium ~0.1-0.15 m inside (corner cutting, controllers.md 3.3)
    assert np.all(tail > 0.05) and np.all(tail < 0.2), (tail.min(), tail.max())
    assert np.ptp(tail, axis=0).max() < 0.01


def test_path_trackers_closed_loop_zero_error_on_circle():
    starts_e, starts_psi = np.array([0.5, -1.0, 1.0]), np.array([0.0, 0.0, -0.3])
    for name in ("pure-pursuit", "stanley", "samson"):
        e = closed_loop(agents.make(name), "circle", starts_e, starts_psi, v_t=1.5, T=50.0)
        assert np.all(np.abs(e[-250:]) < 0.01), (name, e[-1])


def test_as_printed_policies_use_dt():
    obs = circle_obs(0.3, 0.0)[0]
    a1 = agents.make("huang2009-as-printed", dt=0.02).act(obs)
    a2 = agents.make("huang2009-as-printed", dt=1.0).act(obs)
    assert a1[1] != a2[1]
    # the corrected law does not depend on dt
    a_fast, a_slow = agents.make("thesis", dt=0.02).act(obs), agents.make("thesis", dt=1.0).act(obs)
    np.testing.assert_array_equal(a_fast, a_slow)


def test_target_heading_tangent_option():
    obs = circle_obs(0.0, 0.0, R=20.0)
    chord = agents.make("thesis").polar_state(obs.astype(np.float64))
    tang = agents.make("thesis", target_heading="tangent").polar_state(obs.astype(np.float64))
    assert tang["phi_t"][0] < chord["phi_t"][0]  # the tangent at A is behind the chord A->B on a left turn
    with pytest.raises(ConfigError, match="target_heading"):
        agents.make("thesis", target_heading="nope")


# ------------------------------------------------------------------------------------- schedule


def test_schedule_interpolates_and_clamps(tmp_path):
    sched = Schedule(
        speeds=(1.5, 2.0), gains={"lambda_a": (0.1, 0.3), "k_ratio": (0.01, 0.03)}, controller="thesis"
    )
    path = tmp_path / "s.json"
    sched.save(path)
    assert json.loads(path.read_text())["controller"] == "thesis"
    assert Schedule.load(path) == sched
    pol = agents.make("thesis", schedule=str(path))
    obs = np.repeat(line_obs(0.4, 0.1), 4, axis=0)
    obs[:, 8] = [1.0, 1.5, 1.75, 3.0]
    out = pol.act(obs)
    for i, (la, kr) in enumerate([(0.1, 0.01), (0.1, 0.01), (0.2, 0.02), (0.3, 0.03)]):
        ref = agents.make("thesis", lambda_a=la, k_ratio=kr).act(obs[i])
        np.testing.assert_allclose(out[i], ref, rtol=1e-12, atol=1e-12)
    # schedule object accepted directly, other fields stay at their given values
    pol = agents.make("thesis", schedule=sched, lambda_v=0.2)
    g = pol.gains_for(np.array([1.75]))
    assert g.lambda_v == 0.2 and g.lambda_a[0] == pytest.approx(0.2) and g.k1[0] == pytest.approx(0.02 * 50)


def test_schedule_errors(tmp_path):
    with pytest.raises(ConfigError, match="strictly increasing"):
        Schedule(speeds=(2.0, 1.5), gains={"lambda_a": (0.1, 0.2)})
    with pytest.raises(ConfigError, match="2 speeds"):
        Schedule(speeds=(1.5, 2.0), gains={"lambda_a": (0.1,)})
    with pytest.raises(ConfigError, match="not a gain"):
        agents.make("stanley", schedule=Schedule(speeds=(1.5,), gains={"lambda_a": (0.1,)}))
    with pytest.raises(ConfigError, match="for controller 'thesis'"):
        sched = Schedule(speeds=(1.5,), gains={"lambda_a": (0.1,)}, controller="thesis")
        agents.make("huang2009", schedule=sched)
    with pytest.raises(ConfigError, match="not found"):
        agents.make("thesis", schedule=tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        agents.make("thesis", schedule=bad)
    # a scheduled value that is invalid is caught when the policy is made (at every speed of the table)
    with pytest.raises(ConfigError, match=r"lambda_a\[0\]"):
        agents.make("thesis", schedule=Schedule(speeds=(1.5, 2.0), gains={"lambda_a": (-0.1, 0.1)}))


# ------------------------------------------------------------------------------------- convex specifics


def test_convex_solve_stats_and_dpp(convex_policies):
    for pol in convex_policies.values():
        before = pol.solve_stats()  # (the hypothesis test's extreme inputs may have used the fallback)
        pol.act(_random_obs(np.random.default_rng(6), 4))
        st_ = pol.solve_stats()
        assert st_["solves"] == before["solves"] + 4 and st_["failures"] == before["failures"]
        assert st_["median_ms"] > 0
    for name in CONVEX:  # the cvxpy reference builds one parametrised problem
        assert agents.make(name, solver="cvxpy")._problem.is_dpp()


def test_clf_qp_keeps_v2_decreasing_when_feasible(convex_policies):
    """Unconstrained-feasible states: the CLF constraint V2' <= -gamma V2 holds up to the slack."""
    pol = convex_policies["clf-qp"]
    obs = line_obs(np.array([0.6, -0.6, 0.3]), np.array([0.1, -0.1, 0.3]))
    act = pol.act(obs)
    p = polar_state(obs.astype(np.float64))
    g = pol.gains
    v2d = _v2_dot(p["alpha"], p["beta"], p["rho"], act[:, 0], p["v_t"], act[:, 1], p["omega_t"], g.k1, g.k2)
    v2 = (1 - np.cos(p["alpha"])) / g.k1 + (1 - np.cos(p["beta"])) / g.k2
    assert np.all(v2d <= -g.gamma * v2 + 0.05 * v2 + 1e-6)


def test_literal_laws_lose_the_line_at_2mps_corrected_does_not():
    """controllers.md 4.1: from 1 m right of the line at v_t = 2, the printed thesis law and Huang's law
    diverge (the lookahead point does not move at v_t); the corrected law converges."""
    e0, psi0 = np.array([-1.0]), np.array([0.0])
    final = {
        name: closed_loop(agents.make(name), "line", e0, psi0, v_t=2.0, T=60.0)[-1, 0]
        for name in ("thesis", "thesis-as-printed", "huang2009")
    }
    assert abs(final["thesis"]) < 0.01
    assert abs(final["thesis-as-printed"]) > 3.0 and abs(final["huang2009"]) > 3.0, final


@pytest.mark.slow
def test_convex_closed_loop(convex_policies):
    e = closed_loop(convex_policies["mpc"], "circle", np.array([0.5, -1.0]), np.array([0.0, 0.0]), T=30.0)
    assert np.all(np.abs(e[-100:]) < 0.01)
    e = closed_loop(convex_policies["clf-qp"], "line", np.array([0.5, -1.0]), np.zeros(2), v_t=2.0, T=30.0)
    assert np.all(np.abs(e[-100:]) < 0.02)
