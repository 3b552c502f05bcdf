"""The GNSS/INS estimate of the core and the metrics of the measured pose (issue 9, lanenav_gym.metrics.lap:
the measured-pose rule)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agents
import lanenav_gym  # noqa: F401  (registers LaneNav-v0)
from lanenav_gym.metrics import METRIC_KEYS
from lanenav_gym.sim import BatchSim, SimConfig
from tuning.evaluate import run_rows

#: the GNSS/INS terms of a profile's sensors section
EXACT = dict(gnss_noise_std_m=0.0, gnss_bias_std_m=0.0, heading_noise_std_rad=0.0, heading_bias_rad=0.0)


def _cfg(mode: str = "preset", sensors: dict | None = None, **kw) -> SimConfig:
    return SimConfig(profile="field", track="ai-formula", mode=mode, target_speed=1.5,
                     sensors=dict(sensors or {}), **kw)


def _policy(cfg: SimConfig):
    return agents.make("thesis", dt=cfg.dt, v_min=cfg.v_min, v_max_offset=cfg.v_max_offset,
                       omega_max=cfg.omega_max)


def _drive(sim: BatchSim, cfg: SimConfig, steps: int, seed: int = 3) -> dict[str, np.ndarray]:
    pol = _policy(cfg)
    sim.seed(seed)
    obs = sim.reset()
    pol.reset()
    out: dict[str, list] = {k: [] for k in ("x", "e_y", "e_psi", "e_y_meas", "e_psi_meas")}
    for _ in range(steps):
        obs, _, _, _, info = sim.step(pol.act(obs))
        out["x"].append(sim.pose.copy())
        for k in ("e_y", "e_psi", "e_y_meas", "e_psi_meas"):
            out[k].append(getattr(info, k).copy())
    return {k: np.array(v) for k, v in out.items()}


def test_estimate_equals_truth_when_the_gnss_ins_terms_are_zero() -> None:
    cfg = _cfg(sensors=EXACT)
    tr = _drive(BatchSim(cfg, 2), cfg, 150)
    np.testing.assert_array_equal(tr["e_y_meas"], tr["e_y"])
    np.testing.assert_array_equal(tr["e_psi_meas"], tr["e_psi"])
    assert np.abs(tr["e_y"]).max() > 0.01   # the robot did move off the centre line


def test_offset_only_measures_truth_plus_the_offset_across_the_path() -> None:
    """With only a constant-ish offset (tau long, white noise off) the measured lateral error is the true one
    plus the offset's normal component, up to the second-order term b_t^2 / (2 R) (R >= 18 m here)."""
    sig = 0.3
    cfg = _cfg(sensors=dict(EXACT, gnss_bias_std_m=sig, gnss_bias_time_constant_s=120.0))
    tr = _drive(BatchSim(cfg, 1), cfg, 200)
    d = tr["e_y_meas"][:, 0] - tr["e_y"][:, 0]
    assert np.abs(d).max() > 0.02          # the offset is seen
    assert np.abs(d).max() < 5 * sig       # and is of its size (a 5-sigma bound)
    # no heading term: the measured heading error differs only by the path's turn between the foot points
    assert np.abs(tr["e_psi_meas"] - tr["e_psi"]).max() < 5 * sig / 15.0


def test_heading_bias_shifts_the_measured_heading_error_only() -> None:
    cfg = _cfg(sensors=dict(EXACT, heading_bias_rad=0.05))
    tr = _drive(BatchSim(cfg, 1), cfg, 100)
    np.testing.assert_allclose(tr["e_psi_meas"] - tr["e_psi"], 0.05, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(tr["e_y_meas"], tr["e_y"])


def test_vision_trajectory_does_not_depend_on_the_gnss_bias_but_the_measured_error_does() -> None:
    pytest.importorskip("cv2")
    runs = []
    for std, tau in ((0.0, 20.0), (0.6, 40.0)):
        cfg = _cfg("vision", sensors=dict(gnss_bias_std_m=std, gnss_bias_time_constant_s=tau),
                   perception="oracle")
        runs.append(_drive(BatchSim(cfg, 1), cfg, 40))
    a, b = runs
    np.testing.assert_array_equal(a["x"], b["x"])
    np.testing.assert_array_equal(a["e_y"], b["e_y"])
    assert np.abs(a["e_y_meas"] - b["e_y_meas"]).max() > 0.05


def test_preset_measured_error_does_not_grow_with_the_bias_while_the_true_one_does() -> None:
    """Preset mode steers the *estimate* onto the path: a slow smooth offset (field's form: second-order, from
    0 at the start) largely cancels in the measured error and appears in the true one (2 seeds x half a lap,
    thesis gains, field profile)."""
    res = {}
    for std in (0.0, 0.6):
        cfg = _cfg(sensors=dict(gnss_bias_std_m=std, gnss_bias_time_constant_s=60.0, gnss_bias_smoothing_s=5.0,
                                gnss_bias_initial_fraction=0.0))   # the smooth offset, from 0 at the start
        sim = BatchSim(cfg, 2)
        sim.seed(11)
        m = run_rows(sim, _policy(cfg), 0.5 * sim.length)[0]
        res[std] = (np.mean([r["mae_lateral_m"] for r in m]), np.mean([r["mae_lateral_true_m"] for r in m]))
    (meas0, true0), (meas1, true1) = res[0.0], res[0.6]
    assert abs(meas0 - true0) < 0.01           # without an offset only the 2 cm white noise separates them
    assert true1 > true0 + 0.05                # the robot drives (part of) the offset off the path
    # the measured error grows far less than an offset that did not cancel would add (mean |b_n| ~ 0.8 sigma
    # stationary, ~0.3 m over this half lap from 0): the loop follows the slow offset with a lag
    assert meas1 < meas0 + 0.15


def test_metrics_and_info_keys() -> None:
    for key in ("mae_lateral_m", "mae_lateral_true_m", "mae_heading_rad", "mae_heading_true_rad"):
        assert key in METRIC_KEYS
    cfg = _cfg(max_time_s=3.0)
    sim = BatchSim(cfg, 1)
    sim.seed(0)
    (m,) = run_rows(sim, _policy(cfg), sim.length)[0]
    assert set(METRIC_KEYS) <= set(m)
    env = gym.make("LaneNav-v0", profile="field")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert {"lateral_error_measured", "heading_error_measured"} <= set(info)
    env.close()


def test_single_env_equals_row_i_of_a_batch() -> None:
    sensors = dict(gnss_bias_std_m=0.5, gnss_bias_time_constant_s=30.0)
    cfg = _cfg(sensors=sensors)
    batch = _drive(BatchSim(cfg, 3), cfg, 60, seed=5)
    one = _drive(BatchSim(cfg, 1), cfg, 60, seed=7)   # row 2 of the batch is seeded 5 + 2
    np.testing.assert_array_equal(one["e_y_meas"][:, 0], batch["e_y_meas"][:, 2])
    np.testing.assert_array_equal(one["e_psi_meas"][:, 0], batch["e_psi_meas"][:, 2])
    assert not np.array_equal(batch["e_y_meas"][:, 0], batch["e_y_meas"][:, 2])
