"""Differential-drive dynamics: closed-form checks."""

import math

import numpy as np
import pytest

from lanenav_gym.errors import ConfigError
from lanenav_gym.robot import DiffDriveParams, DriveState, drive_step


def ideal(**kw):
    base = dict(max_linear_accel_mps2=1e9, max_angular_accel_radps2=1e9, motor_time_constant_s=0.0)
    base.update(kw)
    return DiffDriveParams(**base)


def run(params, cmd, seconds, dt=0.02, n=1, v0=0.0):
    st = DriveState.zeros(n, params.latency_steps)
    st.ref[:] = (v0, 0.0)
    st.wheels[:] = v0
    for _ in range(int(round(seconds / dt))):
        drive_step(st, np.tile(cmd, (n, 1)), params, dt)
    return st


def test_straight_line_distance():
    st = run(ideal(), [2.0, 0.0], 2.0)
    assert st.pose[0, 0] == pytest.approx(4.0, abs=1e-9)
    assert st.pose[0, 1] == pytest.approx(0.0, abs=1e-12)


def test_constant_turn_is_a_circle_of_radius_v_over_omega():
    v, w = 1.5, 2 * math.pi / 20.0  # period 20 s = 1000 control steps
    st = run(ideal(), [v, w], 2 * math.pi / w)  # one full turn
    assert np.hypot(*st.pose[0, :2]) == pytest.approx(0.0, abs=1e-6)
    st = run(ideal(), [v, w], math.pi / w)  # half turn: at (0, 2R)
    assert st.pose[0, 1] == pytest.approx(2 * v / w, rel=1e-9)
    assert st.pose[0, 0] == pytest.approx(0.0, abs=1e-6)


def test_acceleration_limit_ramps_speed():
    p = DiffDriveParams(max_linear_accel_mps2=1.0, motor_time_constant_s=0.0)
    st = run(p, [2.0, 0.0], 1.0)
    v = 0.5 * st.wheels[0].sum()
    assert v == pytest.approx(1.0, abs=1e-9)
    assert st.pose[0, 0] == pytest.approx(0.5, abs=0.02)


def test_motor_lag_first_order():
    tau = 0.1
    p = DiffDriveParams(max_linear_accel_mps2=1e9, motor_time_constant_s=tau, physics_dt_s=0.001)
    st = run(p, [1.0, 0.0], tau, dt=0.01)
    assert 0.5 * st.wheels[0].sum() == pytest.approx(1 - math.exp(-1), rel=1e-6)


def test_wheel_speed_limit_keeps_turn_radius():
    p = ideal(max_wheel_speed_mps=1.0)
    st = DriveState.zeros(1)
    hits = drive_step(st, np.array([[2.0, 1.0]]), p, 0.02)
    assert hits.wheel[0]
    vl, vr = st.wheels[0]
    assert max(abs(vl), abs(vr)) == pytest.approx(1.0)
    v, w = 0.5 * (vl + vr), (vr - vl) / p.tread_m
    assert v / w == pytest.approx(2.0 / 1.0)


def test_latency_delays_commands():
    p = ideal(latency_steps=3)
    st = DriveState.zeros(1, 3)
    xs = []
    for _ in range(5):
        drive_step(st, np.array([[1.0, 0.0]]), p, 0.02)
        xs.append(st.pose[0, 0])
    assert xs[2] == 0.0 and xs[3] > 0.0


def test_batch_rows_are_independent():
    p = DiffDriveParams()
    st = DriveState.zeros(3)
    cmds = np.array([[1.0, 0.1], [2.0, -0.2], [0.5, 0.0]])
    for _ in range(50):
        drive_step(st, cmds, p, 0.02)
    for i in range(3):
        one = DriveState.zeros(1)
        for _ in range(50):
            drive_step(one, cmds[i:i + 1], p, 0.02)
        np.testing.assert_allclose(one.pose[0], st.pose[i], atol=1e-12)


@pytest.mark.parametrize("field,value", [("tread_m", -0.6), ("physics_dt_s", 0.0), ("latency_steps", -1),
                                         ("motor_time_constant_s", float("nan"))])
def test_bad_params_raise(field, value):
    with pytest.raises(ConfigError, match=field):
        DiffDriveParams(**{field: value})
