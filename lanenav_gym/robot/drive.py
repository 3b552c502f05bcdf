"""Batched differential-drive dynamics of the AI Formula robot: the one actuation model.

The robot is a unicycle driven by two wheels (plus a passive caster): ``v = (v_R + v_L)/2``,
``omega = (v_R - v_L)/tread``. A commanded ``(v, omega)`` (held for the control period, after the
command delay line of the simulation core) passes, in every physics substep h, through

1. rate limits on the reference: ``max_linear_accel_mps2`` while the speed reference rises,
   ``max_linear_decel_mps2`` while it falls (the robot drives forward, v >= 0), and
   ``max_angular_accel_radps2`` on the yaw-rate reference;
2. a first-order body response of v and omega to the reference, time constants ``speed_time_constant_s``
   and ``yaw_time_constant_s`` (0 = none: the body follows the reference);
3. a speed gain and a yaw-rate gain and bias: ``v_eff = speed_gain v_body``,
   ``omega_eff = yaw_rate_gain omega_body + yaw_rate_bias_radps`` (steady-state errors of the real car);
4. wheel targets ``v_eff -+ omega_eff tread/2`` plus optional actuator noise (Gaussian, drawn once per
   control period), the wheel-speed limit (both wheels scaled together so the turn radius is kept) and a
   first-order motor lag (``motor_time_constant_s``) from wheel target to wheel speed;
5. exact integration of the unicycle over the substep (constant v, omega: a circular arc).

With all terms of 1-3 at their ideal values (decel = accel, time constants 0, gains 1, bias 0) the
arithmetic is exactly the model before they existed (a filter with time constant 0 is skipped;
multiplying by 1.0 and adding 0.0 are exact), so the ``ideal`` profile reproduces old results bit for bit.
Measured values (``lanenav_gym.sim``): v and omega from the wheel speeds, omega plus gyro noise
(``SensorParams.gyro_noise_std_radps``) in the observation.

Public AI Formula parameters (aiformula-support/aiformula, MIT): tread 0.60 m, wheel diameter 0.254 m.
``drive_row`` (one robot, one control period) is the model; the simulation core
(``lanenav_gym.sim.core``) runs it for every row.
Field values of the other parameters are in the ``field`` profile (``lanenav_gym/profiles/field.toml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from numba import njit

from lanenav_gym.spec import param, validate


@dataclass(frozen=True, kw_only=True)
class DiffDriveParams:
    """Differential-drive parameters (SI units).

    Attributes:
        tread_m: distance between the two driven wheels [m] (AI Formula: 0.60).
        wheel_diameter_m: driven wheel diameter [m] (AI Formula: 0.254).
        max_wheel_speed_mps: wheel rim speed limit [m/s] (4.0 m/s = 31.5 rad/s at the wheel).
        max_linear_accel_mps2: limit on dv/dt of the speed reference [m/s^2].
        max_linear_decel_mps2: limit on -dv/dt of the speed reference when slowing down [m/s^2].
        max_angular_accel_radps2: limit on domega/dt of the yaw-rate reference [rad/s^2].
        speed_time_constant_s: first-order lag of the body speed behind its reference [s]; 0 = none.
        yaw_time_constant_s: first-order lag of the body yaw rate behind its reference [s]; 0 = none.
        speed_gain: steady-state speed gain (v_eff = speed_gain * v_body).
        yaw_rate_gain: steady-state yaw-rate gain; yaw_rate_bias_radps: yaw-rate offset [rad/s].
        motor_time_constant_s: first-order lag from wheel target to wheel speed [s]; 0 = ideal motors.
        physics_dt_s: physics substep [s]; the control period is split into round(dt / physics_dt) substeps.
        wheel_noise_std_mps: std of Gaussian noise added to each wheel-speed target per control period [m/s].
        latency_steps: actuation delay in control periods (0 = the command acts in the same period).
    """

    tread_m: float = param(0.60, lo=0.1, hi=3.0, unit="m", doc="distance between the driven wheels")
    wheel_diameter_m: float = param(0.254, lo=0.02, hi=2.0, unit="m", doc="driven wheel diameter")
    max_wheel_speed_mps: float = param(4.0, lo=0.0, hi=20.0, lo_open=True, unit="m/s",
                                       doc="wheel rim speed limit")
    max_linear_accel_mps2: float = param(1.0, lo=0.0, hi=1e9, lo_open=True, unit="m/s^2",
                                         doc="limit on dv/dt of the speed reference")
    max_linear_decel_mps2: float = param(1.0, lo=0.0, hi=1e9, lo_open=True, unit="m/s^2",
                                         doc="limit on -dv/dt of the speed reference when slowing down")
    max_angular_accel_radps2: float = param(2.0, lo=0.0, hi=1e9, lo_open=True, unit="rad/s^2",
                                            doc="limit on domega/dt of the yaw-rate reference")
    speed_time_constant_s: float = param(0.0, lo=0.0, hi=5.0, unit="s",
                                         doc="first-order lag of the body speed behind its reference (0 = none)")
    yaw_time_constant_s: float = param(0.0, lo=0.0, hi=5.0, unit="s",
                                       doc="first-order lag of the body yaw rate behind its reference (0 = none)")
    speed_gain: float = param(1.0, lo=0.3, hi=2.0, unit="-", doc="steady-state speed gain")
    yaw_rate_gain: float = param(1.0, lo=0.3, hi=2.0, unit="-", doc="steady-state yaw-rate gain")
    yaw_rate_bias_radps: float = param(0.0, lo=-1.0, hi=1.0, unit="rad/s", doc="yaw-rate offset")
    motor_time_constant_s: float = param(0.05, lo=0.0, hi=5.0, unit="s",
                                         doc="first-order lag from wheel target to wheel speed (0 = ideal)")
    physics_dt_s: float = param(0.01, lo=0.0005, hi=0.1, unit="s", doc="physics substep")
    wheel_noise_std_mps: float = param(0.0, lo=0.0, hi=2.0, unit="m/s",
                                       doc="std of Gaussian noise on each wheel-speed target per period")
    latency_steps: int = param(0, lo=0, hi=500, unit="control periods", doc="actuation delay")

    def __post_init__(self) -> None:
        validate(self)

    @property
    def half_tread_m(self) -> float:
        """Half the tread [m]: wheel speeds are v +- omega * half_tread."""
        return 0.5 * self.tread_m

    @property
    def max_wheel_speed_radps(self) -> float:
        """Wheel-speed limit as an angular speed of the wheel [rad/s]."""
        return self.max_wheel_speed_mps / (0.5 * self.wheel_diameter_m)

    def substeps(self, dt: float) -> int:
        """Number of physics substeps in a control period ``dt`` [s] (at least 1)."""
        return max(1, int(round(dt / self.physics_dt_s)))


@dataclass
class DriveState:
    """State of N robots (arrays of shape (N,), world frame, SI units).

    ``pose`` is (N, 3) = (x [m], y [m], phi [rad], phi unwrapped), ``ref`` (N, 2) the acceleration-limited
    (v [m/s], omega [rad/s]) reference, ``wheels`` (N, 2) the actual (v_L, v_R) rim speeds [m/s],
    ``queue`` (latency_steps, N, 2) the commands still in the actuation delay line.
    """

    pose: NDArray[np.float64]
    ref: NDArray[np.float64]
    wheels: NDArray[np.float64]
    queue: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0, 2)))


def lag_coefficient(time_constant_s: float, h: float) -> float:
    """Per-substep coefficient ``1 - exp(-h / tau)`` of a first-order lag (1.0 = no lag when tau = 0)."""
    return 1.0 - math.exp(-h / time_constant_s) if time_constant_s > 0 else 1.0


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def drive_row(x, y, phi, v_ref, w_ref, v_b, w_b, v_l, v_r, cq, row, qpos, qlen, vc, wc, noise_l, noise_r,
              n_sub, h, acc_up, acc_down, acc_w, a_v, a_w, v_gain, w_gain, w_bias, half_tread, vmax,
              lag):  # pragma: no cover - compiled
    """``n_sub`` physics substeps of one robot (the model of the module docstring).

    ``(vc, wc)`` is the held command; it enters the row's command delay line ``cq[row]`` (a ring buffer of
    ``qlen`` entries at substep resolution, position ``qpos``) every substep and the entry ``qlen - 1``
    substeps old drives the substep (``qlen == 1``: no delay). ``acc_*`` are rate limits per substep
    [m/s, rad/s], ``a_v``/``a_w`` the body-lag coefficients (>= 1: no lag), ``lag`` the motor lag's.
    Returns the new (x, y, phi, v_ref, w_ref, v_b, w_b, v_l, v_r, qpos, accel_hit, wheel_hit).
    """
    inv_tread = 0.5 / half_tread
    ah = False
    wh = False
    vd = vc
    wd = wc
    for _ in range(n_sub):
        if qlen > 1:
            cq[row, qpos, 0] = vc
            cq[row, qpos, 1] = wc
            qpos += 1
            if qpos >= qlen:
                qpos = 0
            vd = cq[row, qpos, 0]        # the oldest entry: the command of qlen - 1 substeps ago
            wd = cq[row, qpos, 1]
        d = vd - v_ref
        if d > acc_up:
            d = acc_up
            ah = True
        elif d < -acc_down:
            d = -acc_down
            ah = True
        v_ref += d
        d = wd - w_ref
        if d > acc_w:
            d = acc_w
            ah = True
        elif d < -acc_w:
            d = -acc_w
            ah = True
        w_ref += d
        if a_v >= 1.0:
            v_b = v_ref
        else:
            v_b += a_v * (v_ref - v_b)
        if a_w >= 1.0:
            w_b = w_ref
        else:
            w_b += a_w * (w_ref - w_b)
        ve = v_gain * v_b
        we = w_gain * w_b + w_bias
        t_l = ve - we * half_tread + noise_l
        t_r = ve + we * half_tread + noise_r
        peak = max(abs(t_l), abs(t_r))
        if peak > vmax:
            sc = vmax / peak
            t_l *= sc
            t_r *= sc
            wh = True
        v_l += lag * (t_l - v_l)
        v_r += lag * (t_r - v_r)
        v = 0.5 * (v_l + v_r)
        dphi = (v_r - v_l) * inv_tread * h
        half = 0.5 * dphi
        h2 = half * half
        # sin(x)/x: the series is exact to double precision for |x| < 0.01 (|dphi| <= 0.02 rad/substep)
        sinc = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0) if abs(half) < 1e-2 else math.sin(half) / half
        chord = v * h * sinc  # exact arc: the chord along the mid heading
        mid = phi + half
        x += chord * math.cos(mid)
        y += chord * math.sin(mid)
        phi += dphi
    return x, y, phi, v_ref, w_ref, v_b, w_b, v_l, v_r, qpos, ah, wh

