"""The batched core: N rows == N singles, masks, lap metrics on closed-form cases."""

import math

import numpy as np
import pytest

import agents
from lanenav_gym.robot import DiffDriveParams
from lanenav_gym.sim import BatchSim, SimConfig
from lanenav_gym.sim.rollout import run_episodes


def test_batch_equals_singles():
    cfg = SimConfig(start_offset_m=1.0, start_heading_rad=0.3, random_start=True,
                    robot=DiffDriveParams(wheel_noise_std_mps=0.03, latency_steps=2))
    n = 5
    batch = BatchSim(cfg, n)
    batch.seed(100)
    ob = batch.reset()
    singles = []
    for i in range(n):
        s = BatchSim(cfg, 1)
        s.seed([100 + i])
        np.testing.assert_array_equal(s.reset()[0], ob[i])
        singles.append(s)
    pol = agents.make("thesis")
    for _ in range(300):
        act = pol.act(ob)
        ob, r, te, tr, _ = batch.step(act)
        for i, s in enumerate(singles):
            o1, r1, _, _, _ = s.step(act[i:i + 1])
            np.testing.assert_array_equal(o1[0], ob[i])
            assert r1[0] == r[i]


def test_inactive_rows_do_not_move():
    sim = BatchSim(SimConfig(), 3)
    sim.seed(0)
    sim.reset()
    before = sim.pose.copy()
    active = np.array([True, False, True])
    _, r, te, tr, info = sim.step(np.tile([1.5, 0.1], (3, 1)), active=active)
    np.testing.assert_array_equal(sim.pose[1], before[1])
    assert r[1] == 0.0 and not te[1] and not tr[1]
    assert not np.array_equal(sim.pose[0], before[0])


def test_reset_mask_only_resets_those_rows():
    sim = BatchSim(SimConfig(), 2)
    sim.seed(0)
    sim.reset()
    for _ in range(20):
        sim.step(np.tile([1.5, 0.0], (2, 1)))
    moved = sim.pose[1].copy()
    sim.reset(mask=np.array([True, False]))
    np.testing.assert_array_equal(sim.pose[1], moved)
    assert sim.t[0] == 0.0 and sim.t[1] > 0


def test_lap_metrics_thesis_preset():
    cfg = SimConfig(target_speed=2.0, profile="ideal")  # the exact robot: a tight closed-form bound
    roll = run_episodes(agents.make("thesis"), cfg, num=1, seed=0, record=True)
    m = roll.metrics[0]
    assert m["lap_completed"]
    assert m["mae_lateral_m"] <= 0.15
    # closed loop CCW: the net heading change is 2 pi; the accumulated |dphi| at least that
    assert m["accumulated_heading_rad"] >= 2 * math.pi - 0.05
    tr = roll.traces[0]
    assert tr["phi"][-1] - tr["phi"][0] == pytest.approx(2 * math.pi, abs=0.2)
    # mean speed = distance / time
    dist = np.sum(np.hypot(np.diff(tr["x"]), np.diff(tr["y"])))
    assert m["mean_speed_mps"] == pytest.approx(dist / tr["t"][-1], rel=0.02)
    assert m["speed_deviation_pct"] == pytest.approx((2.0 - m["mean_speed_mps"]) / 2.0 * 100)
    assert m["lines_seen_fraction"]["2"] == 1.0


def test_off_road_terminates():
    cfg = SimConfig(target_speed=1.5)
    sim = BatchSim(cfg, 1)
    sim.seed(0)
    sim.reset()
    for _ in range(3000):
        _, r, te, tr, info = sim.step(np.array([[1.5, 0.4]]))
        if te[0] or tr[0]:
            break
    assert te[0] and info.off_road[0]
    assert info.reward_terms["departure"][0] < 0


def test_partial_steps_match_single_robots():
    """Rows stepped under an active mask get their own action (regression test)."""
    cfg = SimConfig()
    batch = BatchSim(cfg, 3)
    batch.seed(0)
    batch.reset()
    single = BatchSim(cfg, 1)
    single.seed([2])
    single.reset()
    acts = np.array([[0.8, 0.3], [1.2, -0.3], [1.6, 0.05]])
    active = np.array([False, False, True])
    for _ in range(50):
        batch.step(acts, active=active)
        single.step(acts[2:3])
    np.testing.assert_array_equal(batch.pose[2], single.pose[0])
    start = BatchSim(cfg, 1)
    start.seed([0])
    start.reset()
    np.testing.assert_array_equal(batch.pose[0], start.pose[0])  # inactive rows did not move
