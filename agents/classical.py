"""Classical path trackers on the path estimated from A, B, C (controllers.md 6.3-6.5).

The Frenet errors (e_y left > 0, e_psi = robot heading - path heading) and the curvature kappa come from
:func:`agents.geometry.path_estimate` (the circle through A, B, C; exact on lines and circles).
``1 - kappa e_y`` is floored at 0.1 in the curvature feed-forward (robot near the centre of curvature).

* ``pure-pursuit``: pursuit point G on the estimated path at ``lookahead_offset`` from A (default: G = A, so
  L_d = |A|), ``kappa_pp = 2 y_G / |G|^2``, ``v = clip(min(v_t, omega_max/|kappa_pp|,
  sqrt(a_lat_max/|kappa_pp|)))``, ``omega = clip(v kappa_pp)``.
* ``stanley``: ``psi_d = -atan(k e_y / (k_s + |v|))``,
  ``omega = v kappa cos(e_psi)/(1 - kappa e_y) + k_h wrap(psi_d - e_psi)``, ``v = clip(v_t)``.
* ``samson``: ``omega = v kappa cos(e_psi)/(1 - kappa e_y) - k_e v e_y sin(e_psi)/e_psi - k_psi |v| e_psi``,
  ``v = clip(v_t)`` (V = k_e e^2/2 + e_psi^2/2, V' = -k_psi |v| e_psi^2).

Stanley and Samson use the commanded speed v (not the measured one), so the policies stay stateless and
defined from rest.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from agents.base import OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y, OBS_VT, Policy
from agents import fastpath
from agents.gains import PurePursuitGains, SamsonGains, StanleyGains
from agents.geometry import PathEstimate, path_estimate, point_on_estimate, wrap

FEEDFORWARD_FLOOR = 0.1  # floor on 1 - kappa e_y


def estimate_from_obs(obs: NDArray[np.float64]) -> PathEstimate:
    """Path estimate (e_y, e_psi, kappa, psi_A) of an (N, 11) observation batch."""
    return path_estimate(*(obs[:, i] for i in (OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y)))


def curvature_feedforward(v, kappa, e_y, e_psi) -> NDArray[np.float64]:
    """``v kappa cos(e_psi) / max(1 - kappa e_y, 0.1)`` [rad/s]: the path's turn rate seen by the robot."""
    return v * kappa * np.cos(e_psi) / np.maximum(1.0 - kappa * e_y, FEEDFORWARD_FLOOR)


def pure_pursuit_curvature(gx, gy) -> NDArray[np.float64]:
    """``2 y_G / |G|^2`` [1/m] (0 if G is at the robot)."""
    l2 = gx * gx + gy * gy
    return np.where(l2 > 1e-12, 2.0 * gy / np.maximum(l2, 1e-12), 0.0)


def pure_pursuit_speed(kappa, v_t, omega_max, a_lat_max) -> NDArray[np.float64]:
    """Unsaturated curvature-reduced speed ``min(v_t, omega_max/|kappa|, sqrt(a_lat_max/|kappa|))``."""
    ak = np.abs(kappa)
    safe = np.maximum(ak, 1e-12)
    cap = np.where(ak > 1e-12, np.minimum(omega_max / safe, np.sqrt(a_lat_max / safe)), np.inf)
    return np.minimum(v_t, cap)


def stanley_omega(e_y, e_psi, kappa, v, gains: StanleyGains) -> NDArray[np.float64]:
    """Stanley yaw rate (unclipped) [rad/s]."""
    psi_d = -np.arctan(gains.k * e_y / (gains.k_s + np.abs(v)))
    return curvature_feedforward(v, kappa, e_y, e_psi) + gains.k_h * wrap(psi_d - e_psi)


def samson_omega(e_y, e_psi, kappa, v, gains: SamsonGains) -> NDArray[np.float64]:
    """Samson yaw rate (unclipped) [rad/s]."""
    return (
        curvature_feedforward(v, kappa, e_y, e_psi)
        - gains.k_e * v * e_y * np.sinc(e_psi / np.pi)
        - gains.k_psi * np.abs(v) * e_psi
    )


class PurePursuitPolicy(Policy):
    """``pure-pursuit`` (controllers.md 6.3)."""

    name: ClassVar[str] = "pure-pursuit"
    gains_cls: ClassVar[type] = PurePursuitGains
    FAST_LAW = fastpath.LAW_PURE_PURSUIT
    TUNABLE = {"lookahead_offset": (-1.0, 1.0, "linear"), "a_lat_max": (0.2, 5.0, "log")}

    def _control(self, obs, gains, sat):
        est = estimate_from_obs(obs)
        gx, gy = point_on_estimate(est, obs[:, OBS_A_X], obs[:, OBS_A_Y], gains.lookahead_offset)
        kappa = pure_pursuit_curvature(gx, gy)
        v_t = obs[:, OBS_VT]
        v = sat.clip_v(pure_pursuit_speed(kappa, v_t, sat.omega_max, gains.a_lat_max), v_t)
        return v, sat.clip_omega(v * kappa)


class StanleyPolicy(Policy):
    """``stanley`` (controllers.md 6.4)."""

    name: ClassVar[str] = "stanley"
    gains_cls: ClassVar[type] = StanleyGains
    FAST_LAW = fastpath.LAW_STANLEY
    TUNABLE = {"k": (0.1, 10.0, "log"), "k_h": (0.2, 10.0, "log"), "k_s": (0.05, 5.0, "log")}

    def _control(self, obs, gains, sat):
        est = estimate_from_obs(obs)
        v_t = obs[:, OBS_VT]
        v = sat.clip_v(v_t, v_t)
        return v, sat.clip_omega(stanley_omega(est.e_y, est.e_psi, est.kappa, v, gains))


class SamsonPolicy(Policy):
    """``samson`` (controllers.md 6.5)."""

    name: ClassVar[str] = "samson"
    gains_cls: ClassVar[type] = SamsonGains
    FAST_LAW = fastpath.LAW_SAMSON
    TUNABLE = {"k_e": (0.02, 5.0, "log"), "k_psi": (0.1, 10.0, "log")}

    def _control(self, obs, gains, sat):
        est = estimate_from_obs(obs)
        v_t = obs[:, OBS_VT]
        v = sat.clip_v(v_t, v_t)
        return v, sat.clip_omega(samson_omega(est.e_y, est.e_psi, est.kappa, v, gains))
