"""Vision-mode fidelity mechanisms: lane tracking across frames, target smoothing, the lateral camera offset."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cv2")

from lanenav_gym.perception import pipeline as pl  # noqa: E402
from lanenav_gym.perception.scenes import stadium_track  # noqa: E402
from lanenav_gym.sim import BatchSim, SimConfig  # noqa: E402

CFG = pl.PipelineConfig()
XS = np.linspace(1.0, 12.0, 40)


def _line(y0: float) -> np.ndarray:
    return np.column_stack((XS, np.full_like(XS, y0)))


def test_single_line_side_follows_the_prior_not_the_robot_side() -> None:
    # The robot drifted 1.5 m left: the ego lane's right line is at -0.25 m, but the one line seen is the
    # (left) inner edge at +3.25 m... and with the inner edge broken (junction mouth), only the right line.
    right = _line(-0.25)
    # on its own the pipeline reads a line on the robot's right as the right line
    assert pl.select_ego_lines([right], CFG) == (None, right)
    # a line 0.25 m left of the robot is read as a left line without a prior (centre -1.5 m) ...
    near_left = _line(0.25)
    assert pl.select_ego_lines([near_left], CFG)[0] is near_left
    # ... but as the right line when the previous frame put the centre 2 m left (prior +2.0)
    left, r = pl.select_ego_lines([near_left], CFG, prior=2.0, gate=1.0)
    assert left is None and r is near_left
    # gate: a reading more than gate from the prior is rejected
    assert pl.select_ego_lines([near_left], CFG, prior=0.0, gate=1.0) == (None, None)


def test_pair_selection_prefers_the_pair_near_the_prior() -> None:
    # lines at +1.75, -1.75 (ego lane) and -5.25 (the other lane's far line): two valid pairs
    a, b, c = _line(1.75), _line(-1.75), _line(-5.25)
    assert pl.select_ego_lines([a, b, c], CFG) == (a, b)
    # the previous frame's centre was -3.5 m (the robot was tracking the other lane): keep it
    assert pl.select_ego_lines([a, b, c], CFG, prior=-3.4, gate=1.0) == (b, c)
    # gate 0 = tracking off, whatever the prior
    assert pl.select_ego_lines([a, b, c], CFG, prior=-3.4, gate=0.0) == (a, b)


@pytest.fixture(scope="module")
def stadium():
    return stadium_track()


def _pose(track, s: float, e: float = 0.0) -> np.ndarray:
    x, y, h = track.pose_at(np.array([s]), np.array([e]))
    return np.array([x[0], y[0], h[0]])


def _oracle(**kw):
    from lanenav_gym.perception.vision import VisionPerception

    return VisionPerception("oracle", effects="none", render_images=False, keep_extras=False, **kw)


def test_lateral_camera_offset_shifts_the_perceived_centre(stadium) -> None:
    stage = _oracle()
    pose = _pose(stadium, 5.0)[None]            # on a straight, on the lane centre
    base = stage.observe(stadium, pose, np.array([5.0]), None).targets
    for off in (0.1, -0.2):
        res = stage.observe(stadium, pose, np.array([5.0]), None, rows=np.array([0]),
                            params={"sensors.camera_lateral_offset_m": np.array([off])})
        # the camera sits off m left: the lane looks off m further right (to the pixel footprint, ~2 cm)
        np.testing.assert_allclose(res.targets[0, :, 1] - base[0, :, 1], -off, atol=0.03)
    # rows without params: as before
    again = stage.observe(stadium, pose, np.array([5.0]), None)
    np.testing.assert_array_equal(again.targets, base)


def test_target_smoothing_filters_a_jump_and_reset_forgets(stadium) -> None:
    stage = _oracle()
    p = {"sensors.target_smoothing": np.array([0.5])}
    rows = np.array([3])
    on_centre = _pose(stadium, 5.0)[None]
    left = _pose(stadium, 5.0, 0.4)[None]       # same station, 0.4 m left: the lane looks 0.4 m right
    t0 = stage.observe(stadium, on_centre, np.array([5.0]), None, rows=rows, params=p).targets
    raw = stage.observe(stadium, left, np.array([5.0]), None).targets
    t1 = stage.observe(stadium, left, np.array([5.0]), None, rows=rows, params=p).targets
    # half way between the previous targets (moved into the new frame: +0.4 m right) and the new ones
    prev_moved = t0[0, :, 1] - 0.4
    np.testing.assert_allclose(t1[0, :, 1], 0.5 * (raw[0, :, 1] + prev_moved), atol=1e-9)
    assert abs(t1[0, 0, 1] - raw[0, 0, 1]) > 0.1 or abs(prev_moved[0] - raw[0, 0, 1]) < 0.05
    stage.reset(np.array([False, False, False, True]))
    t2 = stage.observe(stadium, left, np.array([5.0]), None, rows=rows, params=p).targets
    np.testing.assert_allclose(t2, raw, atol=1e-12)        # forgotten: the frame on its own


@pytest.mark.slow
def test_core_passes_row_params_to_the_vision_stage() -> None:
    """A lateral camera offset set per row shifts that row's perceived targets, not the other row's."""
    cfg = SimConfig(profile="ideal", mode="vision", perception="oracle")
    sim = BatchSim(cfg, 2)
    sim.set_row_params({"sensors.camera_lateral_offset_m": np.array([0.0, 0.15])})
    sim.seed(0)
    sim.reset()
    obs, *_ = sim.step(np.array([[1.0, 0.0], [1.0, 0.0]]))
    # both rows drove the same (same seed, start, action); row 1's camera is 0.15 m left
    np.testing.assert_array_equal(sim.pose[0], sim.pose[1])
    np.testing.assert_allclose(obs[1, [1, 3, 5]] - obs[0, [1, 3, 5]], -0.15, atol=0.03)


@pytest.mark.slow
def test_lane_tracking_keeps_row_i_equal_to_a_single_sim_seeded_seed_plus_i() -> None:
    """With the tracker's per-row state on (field profile), row 1 of a batch seeded (5, 6) drives exactly
    like a batch of one seeded 6."""
    import agents

    def run(num: int, seeds: list[int]) -> np.ndarray:
        cfg = SimConfig(profile="field", mode="vision", perception="oracle",
                        sensors={"target_smoothing": 0.3, "target_noise_std_m": 0.02})
        sim = BatchSim(cfg, num)
        assert cfg.sensors.lane_track_gate_m > 0
        sim.seed(seeds)
        obs = sim.reset().copy()
        pol = agents.make("thesis", dt=sim.dt)
        for _ in range(12):                      # 1.2 s: several captures through the tracker
            obs, *_ = sim.step(pol.act(obs))
        return obs.copy()

    np.testing.assert_array_equal(run(2, [5, 6])[1], run(1, [6])[0])
