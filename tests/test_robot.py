"""Differential-drive dynamics: closed-form checks through the one simulation core (BatchSim).

The robot's motion does not depend on the track (the track only judges it), so each test resets a batch
on the default course and measures the displacement in the start frame (x along the start heading,
y to its left); leaving the road is allowed, BatchSim keeps stepping.
"""

import math

import numpy as np
import pytest

from lanenav_gym.errors import ConfigError
from lanenav_gym.robot import DiffDriveParams
from lanenav_gym.sim import BatchSim, SimConfig


def ideal(**kw):
    base = dict(max_linear_accel_mps2=1e9, max_angular_accel_radps2=1e9, motor_time_constant_s=0.0)
    base.update(kw)
    return DiffDriveParams(**base)


def make_sim(robot, n=1, **kw):
    base = dict(target_speed=2.0, omega_max=1.0, max_time_s=1e4, profile="ideal")  # the 0.02 s robot
    base.update(kw)
    sim = BatchSim(SimConfig(robot=robot, **base), n)
    sim.reset()
    return sim


def local(sim, pose0):
    """(N, 3) poses relative to ``pose0`` in its frame: (x forward [m], y left [m], dphi [rad])."""
    d = sim.pose[:, :2] - pose0[:, :2]
    c, s = np.cos(pose0[:, 2]), np.sin(pose0[:, 2])
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], sim.pose[:, 2] - pose0[:, 2]])


def run(sim, cmd, seconds):
    pose0 = sim.pose.copy()
    cmds = np.tile(cmd, (sim.num, 1))
    info = None
    for _ in range(int(round(seconds / sim.dt))):
        *_, info = sim.step(cmds)
    return local(sim, pose0), info


def test_straight_line_distance():
    rel, _ = run(make_sim(ideal()), [2.0, 0.0], 2.0)
    assert rel[0, 0] == pytest.approx(4.0, abs=1e-9)
    assert rel[0, 1] == pytest.approx(0.0, abs=1e-9)


def test_constant_turn_is_a_circle_of_radius_v_over_omega():
    v, w = 1.5, 2 * math.pi / 20.0  # period 20 s = 1000 control steps
    rel, _ = run(make_sim(ideal()), [v, w], math.pi / w)  # half turn: at (0, 2R)
    assert rel[0, 1] == pytest.approx(2 * v / w, rel=1e-9)
    assert rel[0, 0] == pytest.approx(0.0, abs=1e-6)
    assert rel[0, 2] == pytest.approx(math.pi, abs=1e-9)
    rel, _ = run(make_sim(ideal()), [v, w], 2 * math.pi / w)  # one full turn: back at the start
    assert np.hypot(rel[0, 0], rel[0, 1]) == pytest.approx(0.0, abs=1e-6)


def test_acceleration_limit_ramps_speed():
    sim = make_sim(DiffDriveParams(max_linear_accel_mps2=1.0, motor_time_constant_s=0.0))
    rel, info = run(sim, [2.0, 0.0], 1.0)
    assert info.v[0] == pytest.approx(1.0, abs=1e-9)  # 1 m/s^2 for 1 s from rest
    assert info.accel_limit[0]
    assert rel[0, 0] == pytest.approx(0.5, abs=0.02)  # a t^2 / 2
    rel, info = run(sim, [2.0, 0.0], 1.5)  # reaches 2 m/s at t = 2 s, then holds it
    assert info.v[0] == pytest.approx(2.0, abs=1e-9) and not info.accel_limit[0]


def test_motor_lag_first_order():
    tau = 0.1
    p = DiffDriveParams(max_linear_accel_mps2=1e9, motor_time_constant_s=tau, physics_dt_s=0.001)
    _, info = run(make_sim(p, dt=0.01), [1.0, 0.0], tau)
    assert info.v[0] == pytest.approx(1 - math.exp(-1), rel=1e-6)  # one time constant: 63 %


def test_wheel_speed_limit_keeps_turn_radius():
    p = ideal(max_wheel_speed_mps=1.0)
    sim = make_sim(p, target_speed=0.9, v_max_offset=1.1)
    _, info = run(sim, [2.0, 1.0], sim.dt)
    assert info.wheel_limit[0]
    vl, vr = sim.drive.wheels[0]
    assert max(abs(vl), abs(vr)) == pytest.approx(1.0)
    assert info.v[0] / info.omega[0] == pytest.approx(2.0 / 1.0)


def test_latency_delays_commands_by_whole_control_periods():
    sim = make_sim(ideal(latency_steps=3))
    pose0 = sim.pose.copy()
    xs = []
    for _ in range(5):
        sim.step(np.array([[1.0, 0.0]]))
        xs.append(local(sim, pose0)[0, 0])
    assert xs[:3] == [0.0, 0.0, 0.0]  # the start command (at rest) for 3 periods
    assert xs[3] == pytest.approx(1.0 * sim.dt, abs=1e-12) and xs[4] == pytest.approx(2.0 * sim.dt, abs=1e-12)


def test_batch_rows_are_independent():
    cmds = np.array([[1.0, 0.1], [2.0, -0.2], [0.7, 0.0]])
    sim = make_sim(DiffDriveParams(), n=3)
    for _ in range(50):
        sim.step(cmds)
    for i in range(3):
        one = make_sim(DiffDriveParams())
        for _ in range(50):
            one.step(cmds[i:i + 1])
        np.testing.assert_array_equal(one.pose[0], sim.pose[i])
        np.testing.assert_array_equal(one.drive.wheels[0], sim.drive.wheels[i])


@pytest.mark.parametrize("field,value", [("tread_m", -0.6), ("physics_dt_s", 0.0), ("latency_steps", -1),
                                         ("motor_time_constant_s", float("nan"))])
def test_bad_params_raise(field, value):
    with pytest.raises(ConfigError, match=field):
        DiffDriveParams(**{field: value})
