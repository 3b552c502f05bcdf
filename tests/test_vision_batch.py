"""The batched vision core: N rows in one batch equal N single sims; image observations rendered directly
at their size (the road crop) with no lane net; the bench's vision section."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("cv2")
pytestmark = pytest.mark.torch  # one torch thread (tests/conftest.py)

import agents  # noqa: E402
from lanenav_gym import tracks  # noqa: E402
from lanenav_gym.camera.model import Camera, CameraConfig  # noqa: E402
from lanenav_gym.camera.render import Effects, Renderer  # noqa: E402
from lanenav_gym.perception.base import GroundTruthPerception  # noqa: E402
from lanenav_gym.perception.vision import image_camera, road_images  # noqa: E402
from lanenav_gym.sim import BatchSim, SimConfig  # noqa: E402


def _drive(cfg: SimConfig, n: int, seed: int, steps: int):
    """Observations, images and targets of each step of a BatchSim of n rows driven by thesis."""
    sim = BatchSim(cfg, n)
    sim.seed(seed)
    obs = sim.reset()
    pol = agents.make("thesis", dt=sim.dt)
    out = []
    for _ in range(steps):
        obs, *_ = sim.step(pol.act(obs))
        out.append((obs.copy(), sim.images.copy(), sim.targets.copy()))
    return out


@pytest.mark.parametrize("obs, effects", [("vector", "default"), ("image", "dr")])
def test_batched_vision_rows_equal_single_sims(obs, effects):
    """Rows of one batch (one render pass and, for the lane net, one torch call per period over all rows'
    captures) equal single sims seeded seed + i, bit for bit."""
    n, seed, steps = 3, 11, 8
    cfg = SimConfig(mode="vision", perception="net", obs=obs, effects=effects, start_offset_m=0.4,
                    start_heading_rad=0.1, target_speed=1.8)
    batch = _drive(cfg, n, seed, steps)
    assert any(not np.array_equal(batch[k][1], batch[k + 1][1]) for k in range(steps - 1))  # frames change
    for i in range(n):
        single = _drive(cfg, 1, seed + i, steps)
        for (bo, bi, bt), (so, si, st) in zip(batch, single):
            np.testing.assert_array_equal(bo[i], so[0])
            np.testing.assert_array_equal(bi[i], si[0])
            np.testing.assert_array_equal(bt[i], st[0])


def test_image_obs_runs_no_lane_net_and_reports_true_targets():
    cfg = SimConfig(mode="vision", perception="net", obs="image", image_width=96, image_height=40)
    sim = BatchSim(cfg, 2)
    stage = sim.perception
    assert stage._net is None and stage._classical is None and not stage.lanes
    sim.seed(0)
    sim.reset()
    assert sim.images.shape == (2, 40, 96, 3) and sim.images.std() > 5
    truth = GroundTruthPerception(cfg.lookahead_m).observe(sim.track, sim.pose, sim.s, sim.rngs)
    np.testing.assert_array_equal(sim.targets, truth.targets)
    assert sim.left_seen.all() and sim.right_seen.all()
    assert stage.stage_times()["segment"] == 0.0


@pytest.mark.parametrize("size", [(128, 64), (84, 84)])
def test_image_camera_renders_the_road_crop_of_the_frame(size):
    """Rendering with image_camera gives the frame's rows below the crop at the small size: it matches the
    area-resampled crop of the full render to a few grey levels (anti-aliasing at the lower resolution),
    while a crop 4 % of the height off differs by more than 15."""
    tr = tracks.load("ai-formula")
    rd = Renderer(tr, effects=Effects.none())
    cam = Camera(image_camera(CameraConfig(), size[0], size[1], 0.44))
    assert (cam.height, cam.width) == (size[1], size[0])
    for s0 in (5.0, 60.0):
        x, y, h = tr.pose_at(np.array([s0]), np.array([0.3]))
        pose = np.array([x[0], y[0], h[0] + 0.05])
        full = rd.render(pose).image
        small = rd.render(pose, camera=cam, label=False).image
        err = {c: np.abs(road_images(full[None], size, c)[0].astype(int) - small).mean() for c in (0.40, 0.44, 0.48)}
        assert err[0.44] < 6.0, err
        assert err[0.40] > 15.0 and err[0.48] > 15.0, err


def test_dict_obs_image_is_the_resampled_crop_of_the_net_frame():
    from lanenav_gym.envs import LaneNavEnv

    env = LaneNavEnv(mode="vision", perception="oracle", obs="dict", image_width=64, image_height=32)
    o, _ = env.reset(seed=3)
    stage = env.sim.perception
    frame = stage._renderer(env.sim.track).render(env.sim.pose[0], np.random.default_rng(0)).image
    assert o["image"].shape == (32, 64, 3)
    # the same resampling of a frame at the same pose (effects differ by their random draws only)
    assert np.abs(road_images(frame[None], (64, 32), 0.44)[0].astype(int) - o["image"]).mean() < 25


def test_bench_vision_section_keys():
    from lanenav_gym.commands.bench import vision_batch_rates
    from lanenav_gym.console import console

    r = vision_batch_rates("ai-formula", 0.01, 2, console())
    for key in ("vision_single_net_steps_per_s", "vision_batched_net_steps_per_s", "image_obs_steps_per_s"):
        assert r[key] > 0
    assert r["stages"]["image_obs"]["segment_ms_per_frame"] == 0.0
    assert r["stages"]["batched_net"]["segment_ms_per_frame"] > 0.0
