"""Optimisation-based controllers: ``clf-qp`` and ``mpc``.

Two solvers for the same problems (option ``solver``):

* ``"fast"`` (default): the compiled solvers of :mod:`agents.fastpath` for all rows at once (the CLF-QP
  in closed form, the MPC condensed to an H x H box-constrained QP solved by an active-set method); no cvxpy.
* ``"cvxpy"`` (= ``"OSQP"``) or another installed cvxpy solver name (``"CLARABEL"``, ...): the reference
  implementation. It builds ONE parametrised (DPP) problem at construction and solves it per batch
  element in a Python loop (warm-started OSQP; on failure one retry with Clarabel, then a documented
  fallback); about 1-5 ms per solve (imported lazily, only for this option).

``solve_stats()`` reports solve counts, failures and times [ms per row]. An observation row with a
non-finite entry gives a NaN action row (as for every policy, ``Policy.act``).

* ``clf-qp`` (controllers.md 6.1): CLF-QP on the thesis's ``V2 = (1 - cos a)/k1 + (1 - cos b)/k2``::

      min  w_v (v - v_ref)^2 + w_omega (omega - omega_ref)^2 + p d^2
      s.t. a0 + a_v v + a_w omega <= -gamma V2 + d,  d >= 0,  v_min <= v <= v_max,  |omega| <= omega_max

  ``a0 = -(v_t sin b/rho)(sin a/k1 + sin b/k2) - omega_t sin b/k2``,
  ``a_v = (sin a/rho)(sin a/k1 + sin b/k2)``,
  ``a_w = -sin a/k1`` (rho floored at rho_min), ``v_ref`` = eq. 4.25 saturated, ``omega_ref = T`` (holds a),
  phi_t = chord AB, unit-consistent omega_t (as ``thesis``). Fallback: ``(v_ref, clip(omega_ref))``.
* ``mpc`` (controllers.md 6.2, Frenet variant): state (e_y, e_psi) from the path estimate of A, B, C, input
  omega, speed fixed at ``v = clip(v_t)``, horizon ``horizon`` steps of ``dt_model`` s::

      e_y+   = e_y + v dt e_psi + v dt^2/2 (omega - kappa v)
      e_psi+ = e_psi + dt (omega - kappa v)
      J = sum_k q_y e_y^2 + q_psi e_psi^2 (x terminal at k = H) + r_w (omega - kappa v)^2
          + r_dw (omega_k - omega_{k-1})^2,  omega_{-1} = measured omega,  |omega_k| <= omega_max

  The first input is applied (stateless: re-solved every call). Fallback: ``clip(kappa v)``.
"""

from __future__ import annotations

import time
import warnings
from collections import deque
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError

from agents import fastpath
from agents.base import OBS_OMEGA, OBS_VT, Policy
from agents.classical import estimate_from_obs
from agents.gains import ClfQpGains, MpcGains
from agents.lyapunov import polar_state, speed_law

_OK = ("optimal", "optimal_inaccurate")


def import_cvxpy() -> Any:
    """Import cvxpy or raise an ImportError telling how to install it."""
    try:
        import cvxpy as cp
    except ImportError as exc:  # pragma: no cover - depends on the environment
        from lanenav_gym.errors import MissingExtraError

        raise MissingExtraError("clf-qp and mpc need cvxpy: pip install 'lanenav-gym[control]'") from exc
    return cp


class _ConvexPolicy(Policy):
    """Shared solver loop and statistics."""

    OPTIONS: ClassVar[tuple[str, ...]] = ("solver",)
    FALLBACK_SOLVER: ClassVar[str] = "CLARABEL"

    def __init__(self, *, solver: str = "fast", **kwargs: Any) -> None:
        if not isinstance(solver, str):
            raise ConfigError(f"solver must be 'fast', 'cvxpy' or a cvxpy solver name, got {solver!r}")
        solver = "OSQP" if solver.lower() == "cvxpy" else solver
        self._fast = solver.lower() == "fast"
        self._times: deque[float] = deque(maxlen=10000)
        self._n_solves = 0
        self._n_failures = 0
        super().__init__(**kwargs)
        if self._fast:
            self._solver = "fast"
            return
        cp = import_cvxpy()
        if solver.upper() not in cp.installed_solvers():
            raise ConfigError(f"solver {solver!r} is not available; allowed: 'fast', 'cvxpy' or an installed "
                              f"cvxpy solver: {', '.join(cp.installed_solvers())}")
        solver = solver.upper()
        self._cp = cp
        self._solver = solver
        self._build()
        if not self._problem.is_dpp():  # pragma: no cover - guards against edits breaking DPP
            raise RuntimeError(f"{self.name}: problem is not DPP (would recompile every solve)")

    @property
    def solver(self) -> str:
        """``"fast"`` or the cvxpy solver name."""
        return self._solver

    def _fast_law(self) -> int | None:
        return self.FAST_LAW if self._fast else None

    def _fast_done(self, n: int, fails: int, seconds: float) -> None:
        if n:
            self._times.extend([seconds / n] * min(n, 10000))
        self._n_solves += n
        self._n_failures += fails

    def _build(self) -> None:
        raise NotImplementedError

    def _solve(self) -> bool:
        """Solve the current parameter values; True if a finite solution was found."""
        cp = self._cp
        t0 = time.perf_counter()
        ok = False
        for solver in dict.fromkeys((self._solver, self.FALLBACK_SOLVER)):
            try:
                with warnings.catch_warnings():
                    # "Solution may be inaccurate": the status and finiteness are checked below
                    warnings.simplefilter("ignore", UserWarning)
                    self._solve_with(solver)
            except (cp.error.SolverError, ValueError, ArithmeticError):
                continue
            if self._problem.status in _OK and self._solution_finite():
                ok = True
                break
            if solver == self.FALLBACK_SOLVER:
                break
        self._times.append(time.perf_counter() - t0)
        self._n_solves += 1
        self._n_failures += not ok
        return ok

    def _solve_with(self, solver: str) -> None:
        if solver == "OSQP":
            self._problem.solve(solver=solver, warm_start=True, eps_abs=1e-6, eps_rel=1e-6, max_iter=4000)
        else:
            self._problem.solve(solver=solver)

    def _solution_finite(self) -> bool:
        return all(v.value is not None and np.all(np.isfinite(v.value)) for v in self._problem.variables())

    def solve_stats(self) -> dict[str, float]:
        """Number of solves (rows) and failures, and mean / median / max solve time [ms] per row (last
        10000; the compiled solver records each call's time divided by its rows)."""
        t = np.asarray(self._times) * 1e3
        return {
            "solves": float(self._n_solves),
            "failures": float(self._n_failures),
            "mean_ms": float(t.mean()) if t.size else float("nan"),
            "median_ms": float(np.median(t)) if t.size else float("nan"),
            "max_ms": float(t.max()) if t.size else float("nan"),
        }


def _col(x: Any, n: int) -> NDArray[np.float64]:
    return np.broadcast_to(np.asarray(x, dtype=np.float64), (n,))


class ClfQpPolicy(_ConvexPolicy):
    """``clf-qp``: CLF-QP with slack on the thesis's V2 (see module docstring)."""

    name: ClassVar[str] = "clf-qp"
    gains_cls: ClassVar[type] = ClfQpGains
    FAST_LAW = fastpath.LAW_CLF_QP
    TUNABLE = {"gamma": (0.05, 5.0, "log"), "p": (10.0, 1e5, "log"), "lambda_v": (0.005, 0.5, "log")}

    def _build(self) -> None:
        cp = self._cp
        self._v = cp.Variable(name="v")
        self._w = cp.Variable(name="omega")
        self._d = cp.Variable(name="slack", nonneg=True)
        P = {
            k: cp.Parameter(name=k, nonneg=k.startswith("s"))
            for k in ("av", "aw", "rhs", "v_lo", "v_hi", "w_max", "sw_v", "sw_w", "sp", "c_v", "c_w")
        }
        self._p = P
        cost = (
            cp.square(P["sw_v"] * self._v - P["c_v"])
            + cp.square(P["sw_w"] * self._w - P["c_w"])
            + cp.square(P["sp"] * self._d)
        )
        cons = [
            P["av"] * self._v + P["aw"] * self._w - self._d <= P["rhs"],
            self._v >= P["v_lo"],
            self._v <= P["v_hi"],
            self._w <= P["w_max"],
            self._w >= -P["w_max"],
        ]
        self._problem = cp.Problem(cp.Minimize(cost), cons)

    def _control(self, obs, gains, sat):
        n = obs.shape[0]
        p = polar_state(obs)
        rho, a, b, w_t, v_t = p["rho"], p["alpha"], p["beta"], p["omega_t"], p["v_t"]
        k1, k2 = _col(gains.k1, n), _col(gains.k2, n)
        v_ref = sat.clip_v(speed_law(rho, a, b, v_t, gains.lambda_v), v_t)
        rho_s = np.maximum(rho, gains.rho_min)
        sa, sb = np.sin(a), np.sin(b)
        s = sa / k1 + sb / k2
        w_ref = (v_ref * sa - v_t * sb) / rho_s
        V = (1.0 - np.cos(a)) / k1 + (1.0 - np.cos(b)) / k2
        a0 = -(v_t * sb / rho_s) * s - w_t * sb / k2
        a_v = (sa / rho_s) * s
        a_w = -sa / k1
        rhs = -_col(gains.gamma, n) * V - a0
        v_lo, v_hi = sat.v_bounds(v_t)
        v_lo, v_hi = _col(v_lo, n), _col(v_hi, n)
        w_max = _col(sat.omega_max, n)
        sw_v, sw_w, sp = (np.sqrt(_col(x, n)) for x in (gains.w_v, gains.w_omega, gains.p))
        P = self._p
        v_out = np.empty(n)
        w_out = np.empty(n)
        for i in range(n):
            P["av"].value = a_v[i]
            P["aw"].value = a_w[i]
            P["rhs"].value = rhs[i]
            P["v_lo"].value = v_lo[i]
            P["v_hi"].value = v_hi[i]
            P["w_max"].value = w_max[i]
            P["sw_v"].value = sw_v[i]
            P["sw_w"].value = sw_w[i]
            P["sp"].value = sp[i]
            P["c_v"].value = sw_v[i] * v_ref[i]
            P["c_w"].value = sw_w[i] * w_ref[i]
            if self._solve():
                v_out[i] = float(self._v.value)
                w_out[i] = float(self._w.value)
            else:
                v_out[i] = v_ref[i]
                w_out[i] = w_ref[i]
        return sat.clip_v(v_out, v_t), sat.clip_omega(w_out)


class MpcPolicy(_ConvexPolicy):
    """``mpc``: linear Frenet MPC on the estimated path (see module docstring).

    Options: ``horizon`` (steps, default 20), ``dt_model`` [s] (default 0.1), ``solver`` ("fast" or cvxpy).
    """

    name: ClassVar[str] = "mpc"
    gains_cls: ClassVar[type] = MpcGains
    FAST_LAW = fastpath.LAW_MPC
    OPTIONS: ClassVar[tuple[str, ...]] = ("solver", "horizon", "dt_model")
    TUNABLE = {"q_y": (0.5, 100.0, "log"), "q_psi": (0.1, 50.0, "log"), "r_dw": (0.1, 50.0, "log")}

    def __init__(self, *, horizon: int = 20, dt_model: float = 0.1, **kwargs: Any) -> None:
        int_like = isinstance(horizon, (int, np.integer)) and not isinstance(horizon, bool)
        if not int_like or not 2 <= int(horizon) <= 200:
            raise ConfigError(f"horizon must be an integer in [2, 200] steps, got {horizon!r}")
        try:
            dtm = float(dt_model)
        except (TypeError, ValueError):
            raise ConfigError(f"dt_model must be a number [s], got {dt_model!r}") from None
        if not np.isfinite(dtm) or not 0 < dtm <= 1.0:
            raise ConfigError(f"dt_model must be in (0, 1] s, got {dt_model!r}")
        self.horizon = int(horizon)
        self.dt_model = dtm
        super().__init__(**kwargs)

    def _fast_extra(self) -> tuple[float, ...]:
        return (float(self.horizon), self.dt_model)

    def _build(self) -> None:
        cp = self._cp
        H, dt = self.horizon, self.dt_model
        ey = cp.Variable(H + 1, name="e_y")
        ep = cp.Variable(H + 1, name="e_psi")
        w = cp.Variable(H, name="omega")
        names = ("ey0", "ep0", "vdt", "hv", "cy", "cpsi", "w_max", "c_w", "c_dw", "sq_y", "sq_psi",
                 "sq_yN", "sq_psiN", "sr_w", "sr_dw")
        nonneg = ("w_max", "sq_y", "sq_psi", "sq_yN", "sq_psiN", "sr_w", "sr_dw")
        P = {k: cp.Parameter(name=k, nonneg=k in nonneg) for k in names}
        self._p = P
        self._omega = w
        cons = [
            ey[0] == P["ey0"],
            ep[0] == P["ep0"],
            ey[1:] == ey[:-1] + P["vdt"] * ep[:-1] + P["hv"] * w - P["cy"],
            ep[1:] == ep[:-1] + dt * w - P["cpsi"],
            w <= P["w_max"],
            w >= -P["w_max"],
        ]
        cost = (
            cp.sum_squares(P["sq_y"] * ey[1:H])
            + cp.sum_squares(P["sq_psi"] * ep[1:H])
            + cp.square(P["sq_yN"] * ey[H])
            + cp.square(P["sq_psiN"] * ep[H])
            + cp.sum_squares(P["sr_w"] * w - P["c_w"])
            + cp.square(P["sr_dw"] * w[0] - P["c_dw"])
            + cp.sum_squares(P["sr_dw"] * cp.diff(w))
        )
        self._problem = cp.Problem(cp.Minimize(cost), cons)

    def _control(self, obs, gains, sat):
        n = obs.shape[0]
        dt = self.dt_model
        est = estimate_from_obs(obs)
        v_t = obs[:, OBS_VT]
        v = sat.clip_v(v_t, v_t)
        kv = est.kappa * v
        w_max = _col(sat.omega_max, n)
        w_prev = np.clip(obs[:, OBS_OMEGA], -w_max, w_max)
        sq_y, sq_psi, sr_w, sr_dw, term = (np.sqrt(_col(x, n)) for x in
                                           (gains.q_y, gains.q_psi, gains.r_w, gains.r_dw, gains.terminal))
        P = self._p
        w_out = np.empty(n)
        for i in range(n):
            P["ey0"].value = est.e_y[i]
            P["ep0"].value = est.e_psi[i]
            P["vdt"].value = v[i] * dt
            P["hv"].value = 0.5 * v[i] * dt * dt
            P["cy"].value = 0.5 * v[i] * dt * dt * kv[i]
            P["cpsi"].value = dt * kv[i]
            P["w_max"].value = w_max[i]
            P["sq_y"].value = sq_y[i]
            P["sq_psi"].value = sq_psi[i]
            P["sq_yN"].value = sq_y[i] * term[i]
            P["sq_psiN"].value = sq_psi[i] * term[i]
            P["sr_w"].value = sr_w[i]
            P["c_w"].value = sr_w[i] * kv[i]
            P["sr_dw"].value = sr_dw[i]
            P["c_dw"].value = sr_dw[i] * w_prev[i]
            w_out[i] = float(self._omega.value[0]) if self._solve() else kv[i]
        return v, sat.clip_omega(w_out)
