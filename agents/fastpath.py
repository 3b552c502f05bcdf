"""Compiled (numba) per-row evaluation of the built-in controllers, and the QP solvers.

:func:`act_rows` (:func:`qp_rows` for the two QP laws, compiled separately) evaluates a batch of raw
observation rows ``(N, 11)`` for one control law (``law`` = one of the ``LAW_*`` ids) with a parameter
matrix ``prm`` of shape ``(1, P)`` (the same parameters for every row) or ``(N, P)`` (one parameter set
per row: a tuning population or a gain schedule). Layout of a parameter row:
``[v_min, v_max_offset, omega_max, blind_fallback (0/1), dt, gains...]`` with the gains in the gain
dataclass's field order (MPC: then ``horizon``, ``dt_model``, the robot-model flag (0/1), the yaw-rate lag
``tau`` [s] and the last command [rad/s], a per-row column: ``agents.convex.MpcPolicy``); ``Policy._param_rows``
builds it.

Each row goes through the same steps as the numpy path of :meth:`agents.base.Policy.act`: observation
sanitisation (:func:`agents.base.as_obs_batch`; a row with a non-finite entry gives a NaN action), the
law (the formulas of ``agents.lyapunov``, ``agents.classical`` and ``agents.geometry`` written out per
row in the same order of operations, with numpy's NaN semantics for max/min/clip), the saturation and
the blind fallback. The numpy functions stay the readable reference; ``tests/test_fast_control.py``
checks that both paths agree (to 1 ulp; bit for bit on the test machine).

QPs (``agents.convex``):

* ``clf-qp``: the slack is eliminated (``d = max(0, a.z - rhs)``); the clipped reference is optimal if it
  satisfies the CLF constraint, else the optimum is the minimiser over the box of the strictly convex
  quadratic ``w_v (v - v_ref)^2 + w_omega (omega - omega_ref)^2 + p (a.z - rhs)^2`` (interior point or
  the best of the four edge minimisers): exact, no iterations.
* ``mpc``: condensed to ``min 1/2 u'Pu + c'u, lo <= u <= hi`` in ``u_k = omega_k - kappa v`` (H x H,
  P from v, dt_model, the yaw-rate lag and the weights; c from the state; built in O(H^2) from the one
  model step :func:`mpc_model`, which the cvxpy version uses too), solved exactly by a primal
  active-set method (:func:`box_qp`), cold-started from the clipped unconstrained optimum (no warm start,
  like the cvxpy version).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# parameter row layout (shared head)
P_VMIN, P_VOFF, P_WMAX, P_BLIND, P_DT, P_GAINS = range(6)

LAW_THESIS, LAW_THESIS_TANGENT, LAW_THESIS_PRINTED, LAW_HUANG, LAW_HUANG_PRINTED = range(5)
LAW_PURE_PURSUIT, LAW_STANLEY, LAW_SAMSON, LAW_CLF_QP, LAW_MPC = range(5, 10)

POS_LIMIT = 1.0e6  # = agents.base.POS_LIMIT (checked by a test)
SPEED_LIMIT = 1.0e6
_TINY = 1e-12
_GUARD = 1e-12
KAPPA_MAX = 100.0
FEEDFORWARD_FLOOR = 0.1
MPC_MAX_ITER = 50
_PI = np.pi
_NAN = np.nan

_JIT = dict(cache=True, nogil=True, error_model="numpy")


# ------------------------------------------------------------------------------- numpy-semantics helpers
@njit(inline="always", **_JIT)
def _max(a, b):  # np.maximum: NaN if either is NaN
    if a >= b:
        return a
    if a < b:
        return b
    return a + b


@njit(inline="always", **_JIT)
def _min(a, b):  # np.minimum
    if a <= b:
        return a
    if a > b:
        return b
    return a + b


@njit(inline="always", **_JIT)
def _clip(x, lo, hi):  # np.clip = minimum(maximum(x, lo), hi)
    return _min(_max(x, lo), hi)


@njit(inline="always", **_JIT)
def _wrap(a):
    return (a + _PI) % (2.0 * _PI) - _PI


@njit(inline="always", **_JIT)
def _guard(x, tiny):  # agents.geometry.tiny_guard
    if abs(x) < tiny:
        return -tiny if x < 0 else tiny
    return x


@njit(inline="always", **_JIT)
def _sinc(x):  # np.sinc
    y = _PI * (1.0e-20 if x == 0 else x)
    return math.sin(y) / y


@njit(inline="always", **_JIT)
def _printed_heading(px, py, qx, qy):
    return math.atan((qy - py) / _guard(qx - px, _TINY))


@njit(**_JIT)
def path_estimate_row(ax, ay, bx, by, cx, cy):
    """(e_y, e_psi, kappa, psi_a) of agents.geometry.path_estimate for one row."""
    abx, aby = bx - ax, by - ay
    bcx, bcy = cx - bx, cy - by
    cross = abx * bcy - aby * bcx
    den = math.hypot(abx, aby) * math.hypot(bcx, bcy) * math.hypot(cx - ax, cy - ay)
    k = 2.0 * cross / _max(den, _TINY) if den > _TINY else 0.0
    k = _clip(k, -KAPPA_MAX, KAPPA_MAX)
    ab = math.hypot(bx - ax, by - ay)
    phi_ab = math.atan2(by - ay, bx - ax) if ab > _TINY else math.atan2(cy - ay, cx - ax)
    psi_a = phi_ab - math.asin(_clip(0.5 * k * ab, -1.0, 1.0))
    ct, st = math.cos(psi_a), math.sin(psi_a)
    dx, dy = -ax, -ay
    u = dx * ct + dy * st
    w = -dx * st + dy * ct
    r2 = u * u + w * w
    q = (1.0 - k * w) ** 2 + (k * u) ** 2
    e_y = (2.0 * w - k * r2) / (1.0 + math.sqrt(q))
    e_psi = _wrap(-psi_a - math.atan2(k * u, 1.0 - k * w))
    return e_y, e_psi, k, _wrap(psi_a)


@njit(inline="always", **_JIT)
def _feedforward(v, kappa, e_y, e_psi):
    return v * kappa * math.cos(e_psi) / _max(1.0 - kappa * e_y, FEEDFORWARD_FLOOR)


# ------------------------------------------------------------------------------------------- box QP
@njit(**_JIT)
def _chol_solve_free(P, free, g, d, L):
    """d[free] = -P[free, free]^-1 g[free], d[~free] = 0 (Cholesky in L); False if not positive definite."""
    n = P.shape[0]
    idx = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        d[i] = 0.0
        if free[i]:
            idx[m] = i
            m += 1
    for a in range(m):
        for b in range(a + 1):
            s = P[idx[a], idx[b]]
            for c in range(b):
                s -= L[a, c] * L[b, c]
            if a == b:
                if not s > 0.0:
                    return False
                L[a, a] = math.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    y = np.empty(m)
    for a in range(m):
        s = -g[idx[a]]
        for c in range(a):
            s -= L[a, c] * y[c]
        y[a] = s / L[a, a]
    for a in range(m - 1, -1, -1):
        s = y[a]
        for c in range(a + 1, m):
            s -= L[c, a] * y[c]
        y[a] = s / L[a, a]
    for a in range(m):
        d[idx[a]] = y[a]
    return True


@njit(**_JIT)
def box_qp(P, c, lo, hi, x):
    """Minimise ``1/2 x'Px + c'x`` s.t. ``lo <= x <= hi`` (P symmetric positive definite) in place.

    Primal active-set method (Nocedal & Wright, alg. 16.3, for bounds): start at the clipped
    unconstrained optimum with the clipped variables fixed at their bounds; per iteration the Newton step
    on the free variables (Cholesky of the free block), shortened to the first bound it hits (which is
    then fixed); at the minimum over the free variables, the fixed variable whose gradient points most
    into the box is released, or, if none does (to ``1e-11 (1 + max|P| max|x| + max|c|)``), x is the
    optimum. Exact up to rounding, finite. Returns the number of iterations, or -1 if not converged
    within MPC_MAX_ITER + 5n (x is then the last, feasible iterate).
    """
    n = P.shape[0]
    work = np.zeros(n, np.int64)  # 0 free, -1 at lo, +1 at hi
    free = np.ones(n, np.bool_)
    d = np.empty(n)
    g = np.empty(n)
    L = np.empty((n, n))
    _chol_solve_free(P, free, c, d, L)  # unconstrained optimum (d = -P^-1 c)
    pmax, cmax = 0.0, 0.0
    for i in range(n):
        cmax = max(cmax, abs(c[i]))
        for j in range(n):
            pmax = max(pmax, abs(P[i, j]))
        if d[i] <= lo[i]:
            x[i], work[i] = lo[i], -1
        elif d[i] >= hi[i]:
            x[i], work[i] = hi[i], 1
        else:
            x[i] = d[i]
    at_min = False  # x minimises over the free variables (last step was a full Newton step)
    for it in range(MPC_MAX_ITER + 5 * n):
        xmax = 0.0
        for i in range(n):
            s = c[i]
            for j in range(n):
                s += P[i, j] * x[j]
            g[i] = s
            xmax = max(xmax, abs(x[i]))
        if at_min:
            tol = 1e-11 * (1.0 + pmax * xmax + cmax)
            worst, jw = -tol, -1
            for i in range(n):
                m = g[i] * work[i]  # -multiplier of the bound: < 0 means the gradient points into the box
                if work[i] != 0 and -m < worst:
                    worst, jw = -m, i
            if jw < 0:
                return it
            work[jw] = 0
        for i in range(n):
            free[i] = work[i] == 0
        if not _chol_solve_free(P, free, g, d, L):
            return -1
        alpha, block, side = 1.0, -1, 0
        for i in range(n):
            if work[i] == 0:
                if d[i] < 0.0 and x[i] + alpha * d[i] < lo[i]:
                    alpha, block, side = (lo[i] - x[i]) / d[i], i, -1
                elif d[i] > 0.0 and x[i] + alpha * d[i] > hi[i]:
                    alpha, block, side = (hi[i] - x[i]) / d[i], i, 1
        alpha = max(alpha, 0.0)
        for i in range(n):
            if work[i] == 0:
                x[i] = _clip(x[i] + alpha * d[i], lo[i], hi[i])
        if block >= 0:
            x[block] = lo[block] if side < 0 else hi[block]
            work[block] = side
            at_min = False
        else:
            at_min = True
    return -1


@njit(**_JIT)
def mpc_model(v, h, tau):
    """Coefficients of one step of the MPC's Frenet model with a first-order yaw-rate lag (exact
    zero-order-hold discretisation over ``h`` [s]; ``tau`` [s] the lag, 0 = none; ``v`` [m/s])::

        w+     = a w + (1 - a) u                                          a = exp(-h / tau)
        e_psi+ = e_psi + tau (1 - a) w + beta u - h kappa v               beta = h - tau (1 - a)
        e_y+   = e_y + v h e_psi + v tau beta w + v (h^2/2 - tau beta) u - v h^2/2 kappa v

    (w the body yaw rate [rad/s], u the commanded one; with tau = 0 the kinematic model:
    e_psi+ = e_psi + h (u - kappa v), e_y+ = e_y + v h e_psi + v h^2/2 (u - kappa v)).
    Returns ``(a_yp, a_yw, b_y, a_pw, b_p, a_ww, b_w)``: the e_y row (e_psi and w coefficients, input),
    the e_psi row (w coefficient, input) and the w row."""
    if tau > 0.0:
        om = -math.expm1(-h / tau)  # 1 - a
        a = 1.0 - om
        beta = h - tau * om
        return v * h, v * tau * beta, v * (0.5 * h * h - tau * beta), tau * om, beta, a, om
    return v * h, 0.0, 0.5 * v * h * h, 0.0, h, 0.0, 1.0


@njit(**_JIT)
def mpc_omega(e_y, e_psi, w0, v, kv, u_prev, w_max, q_y, q_psi, r_w, r_dw, terminal, H, dt, tau):
    """First input omega_0 [rad/s] of the condensed Frenet MPC (agents.convex); (omega_0, iterations).

    State deviations x = (e_y, e_psi, w - kappa v), input deviations d_k = u_k - kappa v, one step
    x+ = A x + B d (:func:`mpc_model`), so x_k = A^k x_0 + sum_{i<k} m_{k-1-i} d_i with m_j = A^j B.
    Cost (times 1/2) 1/2 d'Pd + c'd: P_ij = sum_{k > max(i,j)} m_{k-1-i}' W_k m_{k-1-j} + R_ij,
    W_k = diag(q_y, q_psi, 0) (times ``terminal`` at k = H), R = r_w I + r_dw (first differences,
    the first one against ``u_prev``); c_i = sum_{k > i} (A^k x_0)' W_k m_{k-1-i}. With r = H-1-i,
    s = H-1-j: P(r, s) = terminal D(r, s) + T(r-1, s-1), T(r, s) = D(r, s) + T(r-1, s-1),
    D(r, s) = m_r' W m_s: O(H^2).
    """
    a_yp, a_yw, b_y, a_pw, b_p, a_ww, b_w = mpc_model(v, dt, tau)
    m = np.empty((H, 3))  # m_j = A^j B
    m[0, 0], m[0, 1], m[0, 2] = b_y, b_p, b_w
    for j in range(1, H):
        y, p, w = m[j - 1, 0], m[j - 1, 1], m[j - 1, 2]
        m[j, 0] = y + a_yp * p + a_yw * w
        m[j, 1] = p + a_pw * w
        m[j, 2] = a_ww * w
    T = np.empty((H, H))  # T[r, s], r <= s
    P = np.empty((H, H))
    for r in range(H):
        for s in range(r, H):
            d = q_y * m[r, 0] * m[s, 0] + q_psi * m[r, 1] * m[s, 1]
            prev = T[r - 1, s - 1] if r > 0 else 0.0
            T[r, s] = d + prev
            pij = terminal * d + prev
            i, j = H - 1 - r, H - 1 - s  # i >= j
            P[i, j] = pij
            P[j, i] = pij
    c = np.zeros(H)
    y, p, w = e_y, e_psi, w0 - kv  # g_k = A^k x_0
    for k in range(1, H + 1):
        y, p, w = y + a_yp * p + a_yw * w, p + a_pw * w, a_ww * w
        wy = q_y * terminal if k == H else q_y
        wp = q_psi * terminal if k == H else q_psi
        gy, gp = wy * y, wp * p
        for i in range(k):
            c[i] += gy * m[k - 1 - i, 0] + gp * m[k - 1 - i, 1]
    for i in range(H):
        P[i, i] += r_w + (2.0 * r_dw if i < H - 1 else r_dw)
        if i > 0:
            P[i, i - 1] -= r_dw
            P[i - 1, i] -= r_dw
    c[0] += r_dw * (kv - u_prev)
    lo = np.full(H, -w_max - kv)
    hi = np.full(H, w_max - kv)
    u = np.empty(H)
    it = box_qp(P, c, lo, hi, u)
    return u[0] + kv, it


@njit(**_JIT)
def mpc_observe_rows(obs, hist_v, hist_w, prev, age_steps, steps, every, hist_u, first_age, dt, tau, cl, out):
    """One call of the MPC's robot-model state (``agents.convex.MpcPolicy``) per row of ``obs`` (N, 11):
    push the measured (v, omega) onto ``hist_v``/``hist_w`` (newest first; NaN as 0), update the targets'
    age (``every``: a new set every call; else a set equal to ``prev`` is one call older, at most
    ``k - 2`` calls), then :func:`mpc_predict_rows` into ``out`` and count the call in ``steps``."""
    n = obs.shape[0]
    k = hist_v.shape[1]
    for r in range(n):
        for j in range(k - 1, 0, -1):
            hist_v[r, j] = hist_v[r, j - 1]
            hist_w[r, j] = hist_w[r, j - 1]
        v, w = obs[r, 6], obs[r, 7]
        hist_v[r, 0] = v if math.isfinite(v) else 0.0
        hist_w[r, 0] = w if math.isfinite(w) else 0.0
        same = steps[r] > 0 and not every
        for j in range(6):
            same = same and obs[r, j] == prev[r, j]
            prev[r, j] = obs[r, j]
        age_steps[r] = min(age_steps[r] + 1, k - 2) if same else 0
    mpc_predict_rows(obs, hist_u, hist_v, hist_w, age_steps, steps, first_age, dt, tau, cl, out)
    for r in range(n):
        steps[r] += 1


@njit(**_JIT)
def mpc_record_rows(hist_u, act):
    """Push the commanded yaw rates ``act[:, 1]`` onto ``hist_u`` (newest first; NaN as 0)."""
    k = hist_u.shape[1]
    for r in range(hist_u.shape[0]):
        for j in range(k - 1, 0, -1):
            hist_u[r, j] = hist_u[r, j - 1]
        u = act[r, 1]
        hist_u[r, 0] = u if math.isfinite(u) else 0.0


@njit(**_JIT)
def mpc_predict_rows(obs, hist_u, hist_v, hist_w, age_steps, steps, first_age, dt, tau, cl, out):
    """Latency compensation of the MPC's robot model (``agents.convex.MpcPolicy.predict_observation``) for
    rows ``obs`` (N, 11) into ``out``: the pose is propagated from the capture (``first_age + age_steps dt``
    s ago) to ``cl`` s from now in substeps of at most min(0.02, dt/2) s: yaw rate ``w`` of the lag model
    (``tau`` [s]; from ``hist_w`` at the sample nearest the capture) driven by the command acting at each
    instant (``hist_u[:, i-1]``, sent i calls ago, acts on [cl - i dt, cl - (i-1) dt); none before the
    reset), speed ``hist_v`` at the nearest sample (newest first; ``steps`` calls since the reset), exact
    yaw integration and midpoint positions; A, B, C are expressed in the propagated frame and ``out[:, 7]``
    is the model's yaw rate at the end."""
    n = obs.shape[0]
    k = hist_u.shape[1]
    h_max = min(0.02, 0.5 * dt)
    for r in range(n):
        for j in range(obs.shape[1]):
            out[r, j] = obs[r, j]
        age = first_age + age_steps[r] * dt
        st = min(steps[r], k - 1)
        j0 = min(int(np.rint(age / dt)), st)
        w = hist_w[r, j0]
        x = 0.0
        y = 0.0
        phi = 0.0
        t = -age
        while cl - t > 1e-9:
            left = cl - t
            i = int(math.ceil(left / dt - 1e-9))
            h = min(h_max, left - (i - 1) * dt, left)
            u = hist_u[r, min(i - 1, k - 1)] if 1 <= i <= steps[r] else 0.0
            jv = min(max(int(np.rint(-t / dt)), 0), st)
            v = hist_v[r, jv]
            if tau > 0.0:
                e = math.exp(-h / tau)
                dphi = u * h + (w - u) * tau * (1.0 - e)
                w = u + (w - u) * e
            else:
                dphi = u * h
                w = u
            mid = phi + 0.5 * dphi
            x += v * h * math.cos(mid)
            y += v * h * math.sin(mid)
            phi += dphi
            t += h
        c, s = math.cos(phi), math.sin(phi)
        for p in range(3):
            dx, dy = obs[r, 2 * p] - x, obs[r, 2 * p + 1] - y
            out[r, 2 * p] = c * dx + s * dy
            out[r, 2 * p + 1] = -s * dx + c * dy
        out[r, 7] = w


@njit(inline="always", **_JIT)
def _q2(z1, z2, wa, wb, r1, r2, p, a1, a2, rhs):
    e = a1 * z1 + a2 * z2 - rhs
    return wa * (z1 - r1) ** 2 + wb * (z2 - r2) ** 2 + p * e * e


@njit(**_JIT)
def clf_qp_solution(v_ref, w_ref, a_v, a_w, rhs, v_lo, v_hi, w_max, w_v, w_w, p):
    """(v, omega) of the CLF-QP (agents.convex) in closed form (see module docstring)."""
    v0 = _clip(v_ref, v_lo, v_hi)
    w0 = _clip(w_ref, -w_max, w_max)
    if a_v * v0 + a_w * w0 <= rhs:
        return v0, w0
    # unconstrained minimiser of q(z) = w_v (v-v_ref)^2 + w_w (w-w_ref)^2 + p (a.z - rhs)^2
    h11 = w_v + p * a_v * a_v
    h22 = w_w + p * a_w * a_w
    h12 = p * a_v * a_w
    b1 = w_v * v_ref + p * a_v * rhs
    b2 = w_w * w_ref + p * a_w * rhs
    det = h11 * h22 - h12 * h12
    vs = (h22 * b1 - h12 * b2) / det
    ws = (h11 * b2 - h12 * b1) / det
    if v_lo <= vs <= v_hi and -w_max <= ws <= w_max:
        return vs, ws
    best_f, best_v, best_w = np.inf, v0, w0
    for e in range(4):
        if e < 2:  # v fixed at a bound, minimise over omega
            vv = v_lo if e == 0 else v_hi
            ww = _clip((b2 - h12 * vv) / h22, -w_max, w_max)
        else:  # omega fixed at a bound
            ww = -w_max if e == 2 else w_max
            vv = _clip((b1 - h12 * ww) / h11, v_lo, v_hi)
        f = _q2(vv, ww, w_v, w_w, v_ref, w_ref, p, a_v, a_w, rhs)
        if f < best_f:
            best_f, best_v, best_w = f, vv, ww
    return best_v, best_w


# ------------------------------------------------------------------------------------------- the laws
@njit(**_JIT)
def _row(o, p, law):
    """(v, omega, 0) of one sanitised observation row (analytic laws); v, omega saturated."""
    ax, ay, bx, by, cx, cy = o[0], o[1], o[2], o[3], o[4], o[5]
    v_t = o[8]
    v_lo = p[P_VMIN]
    v_hi = _max(v_t + p[P_VOFF], p[P_VMIN])
    w_max = p[P_WMAX]
    g = P_GAINS
    if law <= LAW_HUANG_PRINTED:
        rho = math.hypot(ax, ay)
        alpha = math.atan2(ay, ax)
        printed = law == LAW_THESIS_PRINTED or law == LAW_HUANG_PRINTED
        if printed:
            phi_t = _printed_heading(ax, ay, bx, by)
            omega_t = (_printed_heading(bx, by, cx, cy) - phi_t) / p[P_DT]
        else:
            if law == LAW_THESIS_TANGENT:
                phi_t = path_estimate_row(ax, ay, bx, by, cx, cy)[3]
            else:
                phi_t = math.atan2(by - ay, bx - ax)
            d_phi = _wrap(math.atan2(cy - by, cx - bx) - math.atan2(by - ay, bx - ax))
            half = 0.5 * (math.hypot(bx - ax, by - ay) + math.hypot(cx - bx, cy - by))
            omega_t = v_t * d_phi / _max(half, _TINY)
        beta = _wrap(alpha - phi_t)
        lambda_v, lambda_a = p[g], p[g + 1]
        v = (v_t * math.cos(beta) + lambda_v * rho) * math.cos(alpha)
        v = _min(_max(v, v_lo), v_hi)
        sa, sb = math.sin(alpha), math.sin(beta)
        if law == LAW_THESIS or law == LAW_THESIS_TANGENT:
            k1, k2, eps, rho_min = p[g + 2], p[g + 3], p[g + 4], p[g + 5]
            t = (v * math.sin(alpha) - v_t * math.sin(beta)) / _max(rho, rho_min)
            gg = sa / (sa * sa + eps * eps)
            w = t + lambda_a * sa + (k1 / k2) * sb * gg * (t - omega_t)
        elif law == LAW_HUANG:
            eps, rho_min = p[g + 2], p[g + 3]
            t = (v * math.sin(alpha) - v_t * math.sin(beta)) / _max(rho, rho_min)
            r = alpha / (alpha * alpha + eps * eps)
            w = t + lambda_a * alpha + beta * r * (t - omega_t)
        elif law == LAW_THESIS_PRINTED:
            k1, k2 = p[g + 2], p[g + 3]
            cb = math.cos(beta)
            sa_g = _guard(sa, _GUARD)
            rho_g = _max(rho, _GUARD)
            s = sa / k1 + sb / k2
            c2 = k1 * math.sin(2.0 * alpha) / (2.0 * sa_g)
            bracket = (c2 * cb - k1 * sb / sa_g) * v_t - omega_t * k1 * sb / (k2 * sa_g) + c2 * lambda_v * s
            w = lambda_a * sa + (s / rho_g) * bracket
        else:  # LAW_HUANG_PRINTED
            a, b = alpha, beta
            a_g = _guard(a, _GUARD)
            rho_g = _max(rho, _GUARD)
            c2 = math.sin(2.0 * a) / (2.0 * a_g)
            w = (
                lambda_a * a
                + (a + b) / rho_g * (c2 * math.cos(b) - math.sin(b) / a_g) * v_t
                - (b / a_g) * omega_t
                + c2 * lambda_v * (a + b)
            )
    else:
        e_y, e_psi, kappa, psi_a = path_estimate_row(ax, ay, bx, by, cx, cy)
        if law == LAW_PURE_PURSUIT:
            s_la, a_lat = p[g], p[g + 1]
            lt = s_la * _sinc(kappa * s_la / _PI)
            ln = 0.5 * kappa * s_la * s_la * _sinc(kappa * s_la / (2.0 * _PI)) ** 2
            ct, st = math.cos(psi_a), math.sin(psi_a)
            gx = ax + lt * ct - ln * st
            gy = ay + lt * st + ln * ct
            l2 = gx * gx + gy * gy
            kpp = 2.0 * gy / _max(l2, 1e-12) if l2 > 1e-12 else 0.0
            ak = abs(kpp)
            safe = _max(ak, 1e-12)
            cap = _min(w_max / safe, math.sqrt(a_lat / safe)) if ak > 1e-12 else np.inf
            v = _min(_max(_min(v_t, cap), v_lo), v_hi)
            w = v * kpp
        else:
            v = _min(_max(v_t, v_lo), v_hi)
            if law == LAW_STANLEY:
                k, k_h, k_s = p[g], p[g + 1], p[g + 2]
                psi_d = -math.atan(k * e_y / (k_s + abs(v)))
                w = _feedforward(v, kappa, e_y, e_psi) + k_h * _wrap(psi_d - e_psi)
            else:  # LAW_SAMSON
                k_e, k_psi = p[g], p[g + 1]
                w = (
                    _feedforward(v, kappa, e_y, e_psi)
                    - k_e * v * e_y * _sinc(e_psi / _PI)
                    - k_psi * abs(v) * e_psi
                )
    return v, _clip(w, -w_max, w_max), 0


@njit(**_JIT)
def _row_qp(o, p, law):
    """As :func:`_row` for the QP laws (clf-qp, mpc): a separate kernel so that the analytic laws compile
    without the QP solvers."""
    ax, ay, bx, by, cx, cy = o[0], o[1], o[2], o[3], o[4], o[5]
    v_t = o[8]
    v_lo = p[P_VMIN]
    v_hi = _max(v_t + p[P_VOFF], p[P_VMIN])
    w_max = p[P_WMAX]
    g = P_GAINS
    it = 0
    if law == LAW_CLF_QP:
        lambda_v, k1, k2, gamma = p[g], p[g + 1], p[g + 2], p[g + 3]
        w_v, w_w, pp, rho_min = p[g + 4], p[g + 5], p[g + 6], p[g + 7]
        rho = math.hypot(ax, ay)
        a = math.atan2(ay, ax)
        phi_t = math.atan2(by - ay, bx - ax)
        d_phi = _wrap(math.atan2(cy - by, cx - bx) - phi_t)
        half = 0.5 * (math.hypot(bx - ax, by - ay) + math.hypot(cx - bx, cy - by))
        w_t = v_t * d_phi / _max(half, _TINY)
        b = _wrap(a - phi_t)
        v_ref = _min(_max((v_t * math.cos(b) + lambda_v * rho) * math.cos(a), v_lo), v_hi)
        rho_s = _max(rho, rho_min)
        sa, sb = math.sin(a), math.sin(b)
        s = sa / k1 + sb / k2
        w_ref = (v_ref * sa - v_t * sb) / rho_s
        V = (1.0 - math.cos(a)) / k1 + (1.0 - math.cos(b)) / k2
        a0 = -(v_t * sb / rho_s) * s - w_t * sb / k2
        rhs = -gamma * V - a0
        v, w = clf_qp_solution(v_ref, w_ref, (sa / rho_s) * s, -sa / k1, rhs, v_lo, v_hi, w_max, w_v, w_w, pp)
        v = _min(_max(v, v_lo), v_hi)
    else:  # LAW_MPC
        e_y, e_psi, kappa, psi_a = path_estimate_row(ax, ay, bx, by, cx, cy)
        v = _min(_max(v_t, v_lo), v_hi)
        if p[g + 7] > 0.5:  # the robot model: measured speed, lagged yaw rate o[7], the last command
            vm = _clip(o[6], 0.0, v_hi)
            w0, u_prev, tau = o[7], _clip(p[g + 9], -w_max, w_max), p[g + 8]
        else:  # the kinematic model: commanded speed, measured yaw rate as the previous input
            vm = v
            w0 = u_prev = _clip(o[7], -w_max, w_max)
            tau = 0.0
        kv = kappa * vm
        w, it = mpc_omega(e_y, e_psi, w0, vm, kv, u_prev, w_max, p[g], p[g + 1], p[g + 2], p[g + 3],
                          p[g + 4], int(p[g + 5]), p[g + 6], tau)
    return v, _clip(w, -w_max, w_max), it


@njit(inline="always", **_JIT)
def _load_row(obs, r, o):
    """Sanitise raw row ``r`` into ``o`` (agents.base.as_obs_batch); True if all 11 entries are finite."""
    finite = True
    for j in range(11):
        x = obs[r, j]
        finite = finite and math.isfinite(x)
        if j < 6:
            o[j] = _clip(x, -POS_LIMIT, POS_LIMIT)
        elif j < 8:
            o[j] = _clip(x, -SPEED_LIMIT, SPEED_LIMIT)
        elif j == 8:
            o[j] = _clip(x, 0.0, SPEED_LIMIT)
        else:
            o[j] = x
    return finite


@njit(inline="always", **_JIT)
def _store_row(v, w, o, p, finite, out, r):
    """Blind fallback, NaN for a non-finite row (as Policy.act), write the action."""
    if p[P_BLIND] > 0.5 and o[9] < 0.5 and o[10] < 0.5:
        v, w = p[P_VMIN], 0.0
    if not finite:
        v, w = _NAN, _NAN
    out[r, 0] = v
    out[r, 1] = w


@njit(**_JIT)
def act_rows(obs, prm, law, out):
    """Evaluate ``law`` on raw observation rows ``obs`` (N, 11) float64 into ``out`` (N, 2).

    ``prm``: (1, P) or (N, P) parameter rows (layout in the module docstring). Returns the number of
    QP rows that did not converge (always 0 here; see :func:`qp_rows`).
    """
    per_row = prm.shape[0] > 1
    o = np.empty(11)
    for r in range(obs.shape[0]):
        p = prm[r] if per_row else prm[0]
        finite = _load_row(obs, r, o)
        v, w, _ = _row(o, p, law)
        _store_row(v, w, o, p, finite, out, r)
    return 0


@njit(**_JIT)
def qp_rows(obs, prm, law, out):
    """As :func:`act_rows` for ``LAW_CLF_QP`` and ``LAW_MPC``; returns the number of unconverged QPs."""
    per_row = prm.shape[0] > 1
    o = np.empty(11)
    fails = 0
    for r in range(obs.shape[0]):
        p = prm[r] if per_row else prm[0]
        finite = _load_row(obs, r, o)
        v, w, it = _row_qp(o, p, law)
        fails += it < 0
        _store_row(v, w, o, p, finite, out, r)
    return fails
