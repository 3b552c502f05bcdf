"""The thesis's polar-coordinate Lyapunov laws (eqs. 4.25, 4.29) and Huang's comparative law.

Polar state of the target point A in the robot frame (robot heading phi = 0):
``rho = |A|``, ``alpha = theta = atan2(A_y, A_x)``, ``beta = wrap(theta - phi_t)``.

* ``thesis`` (default, corrected and safely evaluated, controllers.md sections 1.1 and 2)::

      v     = clip((v_t cos b + lambda_v rho) cos a)                      (eq. 4.25, saturated)
      T     = (v sin a - v_t sin b) / max(rho, rho_min)                  (bearing rate, saturated v)
      omega = clip(T + lambda_a sin a + (k1/k2) sin b g(a) (T - omega_t)),  g(a) = sin a/(sin^2 a + eps^2)

  with the unit-consistent ``omega_t = v_t wrap(phi_BC - phi_AB) / ((|AB| + |BC|)/2)`` and, by default,
  ``phi_t = phi_AB`` (the chord heading A -> B, what the thesis uses as the target heading;
  ``target_heading="tangent"`` uses the tangent at A of the circle through A, B, C instead, which reduces
  the steady-state offset on curves, controllers.md 4.2). When omega is not clipped,
  ``V2' = -lambda_a sin^2 a / k1 + eps^2/(sin^2 a + eps^2) sin b beta' / k2``.
* ``thesis-as-printed``: eq. 4.29 exactly as printed (the misplaced bracket included), eq. 4.25 for v,
  ``omega_t = (arctan(dy_BC/dx_BC) - arctan(dy_AB/dx_AB))/dt`` (eqs. 3.17-3.19),
  ``phi_t = arctan(dy_AB/dx_AB)``;
  only 1e-12 guards on sin a, alpha, rho and dx against 0/0; then the same saturation.
* ``huang2009``: ``omega = T + lambda_a a + b a/(a^2 + eps^2) (T - omega_t)`` (the exact simplification of
  the printed law, regularised; T from the saturated v and the floored rho; unit-consistent omega_t).
* ``huang2009-as-printed``: the thesis's printed comparative law, same omega_t and guards as
  ``thesis-as-printed``.

Pure functions ``*_omega(rho, alpha, beta, v, v_t, omega_t, gains)`` return the UNCLIPPED omega; ``v`` is
the (saturated) speed used inside T (ignored by the printed laws, which substitute eq. 4.25 symbolically).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError

from agents.base import OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y, OBS_VT, Policy
from agents import fastpath
from agents.gains import HuangGains, HuangPrintedGains, ThesisGains, ThesisPrintedGains
from agents.geometry import (
    chord_heading,
    omega_t_physical,
    omega_t_printed,
    path_estimate,
    polar,
    printed_heading,
    tiny_guard,
    wrap,
)

_GUARD = 1e-12

# ---------------------------------------------------------------------------------------------- laws


def speed_law(rho, alpha, beta, v_t, lambda_v) -> NDArray[np.float64]:
    """Eq. 4.25, unsaturated: ``v = (v_t cos b + lambda_v rho) cos a`` [m/s]."""
    return (v_t * np.cos(beta) + lambda_v * rho) * np.cos(alpha)


def bearing_rate(rho, alpha, beta, v, v_t, rho_min) -> NDArray[np.float64]:
    """``T = theta' = (v sin a - v_t sin b) / max(rho, rho_min)`` [rad/s]."""
    return (v * np.sin(alpha) - v_t * np.sin(beta)) / np.maximum(rho, rho_min)


def thesis_omega(rho, alpha, beta, v, v_t, omega_t, gains: ThesisGains) -> NDArray[np.float64]:
    """Corrected, regularised thesis law (unclipped omega [rad/s]); ``v`` = the saturated speed."""
    sa, sb = np.sin(alpha), np.sin(beta)
    t = bearing_rate(rho, alpha, beta, v, v_t, gains.rho_min)
    g = sa / (sa * sa + np.square(gains.eps))
    return t + gains.lambda_a * sa + gains.kappa_r * sb * g * (t - omega_t)


def thesis_printed_omega(rho, alpha, beta, v, v_t, omega_t, gains: ThesisPrintedGains) -> NDArray[np.float64]:
    """Eq. 4.29 as printed (unclipped); ``v`` unused. Guards: sin a, rho to +-1e-12 (no other change)."""
    k1, k2, lv = gains.k1, gains.k2, gains.lambda_v
    sa, sb, cb = np.sin(alpha), np.sin(beta), np.cos(beta)
    sa_g = tiny_guard(sa, _GUARD)
    rho_g = np.maximum(rho, _GUARD)
    s = sa / k1 + sb / k2
    c2 = k1 * np.sin(2.0 * alpha) / (2.0 * sa_g)  # k1 sin 2a / (2 sin a), as printed
    bracket = (c2 * cb - k1 * sb / sa_g) * v_t - omega_t * k1 * sb / (k2 * sa_g) + c2 * lv * s
    return gains.lambda_a * sa + (s / rho_g) * bracket


def huang_omega(rho, alpha, beta, v, v_t, omega_t, gains: HuangGains) -> NDArray[np.float64]:
    """Huang's law, simplest form, regularised: ``T + lambda_a a + b a/(a^2+eps^2) (T - omega_t)``."""
    t = bearing_rate(rho, alpha, beta, v, v_t, gains.rho_min)
    r = alpha / (alpha * alpha + np.square(gains.eps))
    return t + gains.lambda_a * alpha + beta * r * (t - omega_t)


def huang_printed_omega(rho, alpha, beta, v, v_t, omega_t, gains: HuangPrintedGains) -> NDArray[np.float64]:
    """The thesis's printed comparative law (unclipped); ``v`` unused; alpha, rho guarded to 1e-12."""
    a, b = alpha, beta
    a_g = tiny_guard(a, _GUARD)
    rho_g = np.maximum(rho, _GUARD)
    c2 = np.sin(2.0 * a) / (2.0 * a_g)
    return (
        gains.lambda_a * a
        + (a + b) / rho_g * (c2 * np.cos(b) - np.sin(b) / a_g) * v_t
        - (b / a_g) * omega_t
        + c2 * gains.lambda_v * (a + b)
    )


# ---------------------------------------------------------------------------------------------- policies

_TARGET_HEADINGS = ("chord", "tangent")


def polar_state(
    obs: NDArray[np.float64], *, printed: bool = False, target_heading: str = "chord", dt: float = 0.02
) -> dict[str, NDArray[np.float64]]:
    """rho [m], alpha, beta [rad], phi_t [rad], omega_t [rad/s], v_t [m/s] of an (N, 11) batch.

    ``printed``: phi_t and omega_t as printed (arctan of ratios, /dt); else phi_t = chord A->B heading
    (``target_heading="chord"``) or the tangent at A (``"tangent"``) and the unit-consistent omega_t.
    """
    ax, ay, bx, by, cx, cy = (obs[:, i] for i in (OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y))
    v_t = obs[:, OBS_VT]
    rho, alpha = polar(ax, ay)
    if printed:
        phi_t = printed_heading(ax, ay, bx, by)
        omega_t = omega_t_printed(ax, ay, bx, by, cx, cy, dt)
    else:
        if target_heading == "chord":
            phi_t = chord_heading(ax, ay, bx, by)
        elif target_heading == "tangent":
            phi_t = path_estimate(ax, ay, bx, by, cx, cy).psi_a
        else:
            raise ConfigError(f"target_heading must be one of {_TARGET_HEADINGS}, got {target_heading!r}")
        omega_t = omega_t_physical(ax, ay, bx, by, cx, cy, v_t)
    beta = wrap(alpha - phi_t)
    return {"rho": rho, "alpha": alpha, "beta": beta, "phi_t": phi_t, "omega_t": omega_t, "v_t": v_t}



class _PolarPolicy(Policy):
    """Shared evaluation: polar state from A (and phi_t), omega_t, eq. 4.25, the omega law, saturation."""

    printed: ClassVar[bool] = False
    OPTIONS: ClassVar[tuple[str, ...]] = ("target_heading",)

    def __init__(self, *, target_heading: str = "chord", **kwargs: Any) -> None:
        if self.printed and target_heading != "chord":
            raise ConfigError(
                f"{self.name!r} uses the printed chord heading only; got target_heading={target_heading!r}"
            )
        if target_heading not in _TARGET_HEADINGS:
            raise ConfigError(f"target_heading must be one of {_TARGET_HEADINGS}, got {target_heading!r}")
        self.target_heading = target_heading
        super().__init__(**kwargs)

    def _fast_law(self) -> int | None:
        if self.FAST_LAW == fastpath.LAW_THESIS and self.target_heading == "tangent":
            return fastpath.LAW_THESIS_TANGENT
        return self.FAST_LAW

    @staticmethod
    def _law(rho, alpha, beta, v, v_t, omega_t, gains):  # pragma: no cover - overridden
        raise NotImplementedError

    def polar_state(self, obs: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Polar state of an (N, 11) batch as this policy sees it (see :func:`polar_state`)."""
        return polar_state(obs, printed=self.printed, target_heading=self.target_heading, dt=self.dt)

    def _control(self, obs, gains, sat):
        p = self.polar_state(obs)
        v = sat.clip_v(speed_law(p["rho"], p["alpha"], p["beta"], p["v_t"], gains.lambda_v), p["v_t"])
        w = self._law(p["rho"], p["alpha"], p["beta"], v, p["v_t"], p["omega_t"], gains)
        return v, sat.clip_omega(w)


class ThesisPolicy(_PolarPolicy):
    """``thesis``: the corrected, regularised thesis law (default controller)."""

    name: ClassVar[str] = "thesis"
    gains_cls: ClassVar[type] = ThesisGains
    # wide enough that tuned optima do not sit on the box (tuning report: lambda_a ~ 14-18, k_ratio -> 0)
    TUNABLE = {
        "lambda_v": (1e-4, 0.5, "log"),
        "lambda_a": (0.02, 30.0, "log"),
        "k_ratio": (1e-5, 1.0, "log"),
    }
    FAST_LAW = fastpath.LAW_THESIS
    _law = staticmethod(thesis_omega)


class ThesisPrintedPolicy(_PolarPolicy):
    """``thesis-as-printed``: eq. 4.29 and omega_t = (phi_BC - phi_AB)/dt exactly as printed."""

    name: ClassVar[str] = "thesis-as-printed"
    gains_cls: ClassVar[type] = ThesisPrintedGains
    printed = True
    TUNABLE = {
        "lambda_v": (0.005, 0.5, "log"),
        "lambda_a": (0.02, 3.0, "log"),
        "k1": (0.05, 10.0, "log"),
        "k2": (1.0, 500.0, "log"),
    }
    FAST_LAW = fastpath.LAW_THESIS_PRINTED
    _law = staticmethod(thesis_printed_omega)


class HuangPolicy(_PolarPolicy):
    """``huang2009``: Huang's comparative law, regularised and with the unit-consistent omega_t."""

    name: ClassVar[str] = "huang2009"
    gains_cls: ClassVar[type] = HuangGains
    TUNABLE = {"lambda_v": (0.005, 0.5, "log"), "lambda_a": (0.02, 3.0, "log")}
    FAST_LAW = fastpath.LAW_HUANG
    _law = staticmethod(huang_omega)


class HuangPrintedPolicy(_PolarPolicy):
    """``huang2009-as-printed``: the comparative law and omega_t exactly as printed in the thesis."""

    name: ClassVar[str] = "huang2009-as-printed"
    gains_cls: ClassVar[type] = HuangPrintedGains
    printed = True
    TUNABLE = {"lambda_v": (0.005, 0.5, "log"), "lambda_a": (0.02, 3.0, "log")}
    FAST_LAW = fastpath.LAW_HUANG_PRINTED
    _law = staticmethod(huang_printed_omega)
