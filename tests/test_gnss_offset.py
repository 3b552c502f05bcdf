"""The smooth (second-order Gauss-Markov) GNSS/INS offset of the core's estimate (issue 9):
``sensors.gnss_bias_smoothing_s`` and ``sensors.gnss_bias_initial_fraction`` (lanenav_gym.sim.timing)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
from lanenav_gym.errors import ConfigError
from lanenav_gym.sim import BatchSim, SimConfig
from lanenav_gym.sim import core as C
from lanenav_gym.sim.timing import SensorParams

SIG, TAU, SMOOTH = 0.6, 30.0, 4.0
DT = 0.1   # the field profile's control period


def _cfg(**sensors) -> SimConfig:
    base = dict(gnss_noise_std_m=0.0, heading_noise_std_rad=0.0, gnss_bias_std_m=SIG,
                gnss_bias_time_constant_s=TAU, gnss_bias_smoothing_s=0.0, gnss_bias_initial_fraction=1.0)
    return SimConfig(profile="field", track="ai-formula", mode="preset", target_speed=1.5,
                     sensors={**base, **sensors})


def _offsets(cfg: SimConfig, n: int, steps: int, seed: int = 7) -> np.ndarray:
    """The x offset of every row after reset and after each control period, (steps + 1, n) [m]."""
    sim = BatchSim(cfg, n)
    pol = agents.make("thesis", dt=cfg.dt, v_min=cfg.v_min, v_max_offset=cfg.v_max_offset,
                      omega_max=cfg.omega_max)
    sim.seed(seed)
    obs = sim.reset()
    pol.reset()
    out = [sim.state[:, C._BX].copy()]
    for _ in range(steps):
        obs = sim.step(pol.act(obs))[0]
        out.append(sim.state[:, C._BX].copy())
    return np.array(out)


def _lag_cov(a: float, c: float, s_u2: float, k: int, terms: int = 2000) -> float:
    """Cov(y_t, y_{t+k}) of y = (1 - c) sum_j c^j u_{t-j}, u an AR(1) of decay a and variance s_u2 (the
    definition as a double sum, not the recursion the core runs)."""
    j = np.arange(terms)
    cj = c ** j
    lag = k + j[None, :] - j[:, None]            # u_{t+k-l} against u_{t-j}: lag k - l + j
    return float((1 - c) ** 2 * s_u2 * (cj[:, None] * cj[None, :] * a ** np.abs(lag)).sum())


@pytest.fixture(scope="module")
def smooth_run() -> np.ndarray:
    return _offsets(_cfg(gnss_bias_smoothing_s=SMOOTH), 1500, 120)


def test_smooth_offset_keeps_the_stationary_std(smooth_run: np.ndarray) -> None:
    """Drawn stationary at reset and stationary after: the std across 1500 rows is sigma (standard error of
    a std of 1500 normal samples: 1.8 %; bound 6 %)."""
    for t in (0, 60, 120):
        assert np.std(smooth_run[t]) == pytest.approx(SIG, rel=0.06), t


def test_smooth_offset_correlation_is_the_filtered_ou_one(smooth_run: np.ndarray) -> None:
    a, c = math.exp(-DT / TAU), math.exp(-DT / SMOOTH)
    var0 = _lag_cov(a, c, 1.0, 0)
    for k in (10, 50, 120):
        rho = _lag_cov(a, c, 1.0, k) / var0
        got = np.corrcoef(smooth_run[0], smooth_run[k])[0, 1]
        assert got == pytest.approx(rho, abs=0.05), (k, got, rho)   # SE of a correlation, n = 1500: < 0.026
    assert _lag_cov(a, c, 1.0, 120) / var0 < 0.8     # the lags tested are not all ~1


def test_smooth_offset_increments_scale_with_dt_not_sqrt_dt(smooth_run: np.ndarray) -> None:
    """Over lags << smoothing time the smooth offset moves linearly (std of the m-step increment ~ m); the
    plain Ornstein-Uhlenbeck offset like a random walk (~ sqrt(m))."""
    plain = _offsets(_cfg(), 1500, 12)
    for run, expect in ((smooth_run, 4.0), (plain, 2.0)):
        d1 = np.std(run[9] - run[8])
        d4 = np.std(run[12] - run[8])
        assert d4 / d1 == pytest.approx(expect, rel=0.15)
    # and the smooth one is much smoother per control period than the plain one of the same std
    assert np.std(smooth_run[9] - smooth_run[8]) < 0.3 * np.std(plain[9] - plain[8])


def test_initial_fraction_zero_starts_exact_then_wanders() -> None:
    run = _offsets(_cfg(gnss_bias_smoothing_s=SMOOTH, gnss_bias_initial_fraction=0.0), 400, 100)
    assert np.all(run[0] == 0.0)
    assert 0.05 < np.std(run[100]) < SIG


def test_initial_fraction_scales_the_plain_reset_draw() -> None:
    full = _offsets(_cfg(), 8, 0)[0]
    half = _offsets(_cfg(gnss_bias_initial_fraction=0.5), 8, 0)[0]
    np.testing.assert_allclose(half, 0.5 * full, rtol=1e-12, atol=0)


def test_defaults_leave_the_plain_offset_bit_for_bit() -> None:
    """The new fields at their defaults (smoothing 0, stationary start) give the same stream as before:
    the same as writing the defaults explicitly, and ideal draws nothing."""
    a = _offsets(_cfg(), 4, 30)
    b = _offsets(_cfg(gnss_bias_smoothing_s=0.0, gnss_bias_initial_fraction=1.0), 4, 30)
    np.testing.assert_array_equal(a, b)
    assert SensorParams().gnss_bias_smoothing_s == 0.0 and SensorParams().gnss_bias_initial_fraction == 1.0
    ideal = SimConfig(profile="ideal", track="ai-formula", mode="preset", target_speed=1.5)
    sim = BatchSim(ideal, 2)
    sim.set_row_params({"sensors.gnss_bias_smoothing_s": np.array([5.0, 5.0])})
    sim.seed(1)
    sim.reset()
    assert np.all(sim.state[:, C._BX] == 0.0) and np.all(sim.state[:, C._UX] == 0.0)


def test_batched_rows_equal_single_runs_and_repeat() -> None:
    cfg = _cfg(gnss_bias_smoothing_s=SMOOTH, gnss_bias_initial_fraction=0.3)
    batch = _offsets(cfg, 3, 40, seed=11)
    again = _offsets(cfg, 3, 40, seed=11)
    np.testing.assert_array_equal(batch, again)
    for i in range(3):
        single = _offsets(cfg, 1, 40, seed=11 + i)
        np.testing.assert_array_equal(single[:, 0], batch[:, i])


@pytest.mark.parametrize("field,value", [("gnss_bias_smoothing_s", -1.0), ("gnss_bias_initial_fraction", 1.5)])
def test_bad_values_are_config_errors(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        SensorParams(**{field: value})
