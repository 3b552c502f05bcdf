"""Camera model: intrinsics scaling, exact ground homography, projection round trips, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lanenav_gym.camera import Camera, CameraConfig, CameraRandomisation
from lanenav_gym.errors import ConfigError

CONFIGS = [
    CameraConfig(),
    CameraConfig(pitch=0.05, roll=-0.02, yaw=0.01, mount_height=0.6),
    CameraConfig(width=640, height=400, pitch=-0.03, roll=0.03, mount_x=0.2, mount_y=-0.1),
]


def test_zedx_intrinsics_scaled_to_render_resolution() -> None:
    cam = Camera()
    assert (cam.width, cam.height) == (320, 200)
    assert cam.K[0, 0] == pytest.approx(377.374 / 3.0)
    assert cam.K[1, 1] == pytest.approx(377.374 / 3.0)
    assert cam.K[0, 2] == pytest.approx((495.006 + 0.5) / 3.0 - 0.5)
    assert cam.K[1, 2] == pytest.approx((301.719 + 0.5) / 3.0 - 0.5)
    assert math.degrees(cam.hfov) == pytest.approx(104.0, abs=1.5)
    np.testing.assert_allclose(cam.t, [0.055, 0.0, 0.54])


def test_level_camera_geometry() -> None:
    cam = Camera()
    # a point straight ahead on the ground lands on the principal column, below the principal row
    uv, ok = cam.ground_to_image([[5.055, 0.0]])
    assert ok[0]
    assert uv[0, 0] == pytest.approx(cam.K[0, 2])
    assert uv[0, 1] == pytest.approx(cam.K[1, 2] + cam.K[1, 1] * 0.54 / 5.0)
    # a point to the left appears left of the centre
    uv, _ = cam.ground_to_image([[5.055, 1.0]])
    assert uv[0, 0] < cam.K[0, 2]
    # the horizon of a level camera is the principal row
    hz = cam.horizon_line()
    assert -(hz[0] * 10 + hz[2]) / hz[1] == pytest.approx(cam.K[1, 2])


@pytest.mark.parametrize("cfg", CONFIGS)
def test_homography_matches_full_projection(cfg: CameraConfig) -> None:
    cam = Camera(cfg)
    rng = np.random.default_rng(0)
    xy = np.column_stack((rng.uniform(1.0, 30.0, 200), rng.uniform(-8.0, 8.0, 200)))
    uv_h, ok = cam.ground_to_image(xy)
    uv_p, depth = cam.project(np.column_stack((xy, np.zeros(len(xy)))))
    assert ok.all() and (depth > 0).all()
    np.testing.assert_allclose(uv_h, uv_p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.H_img_from_ground @ cam.H_ground_from_img, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("cfg", CONFIGS)
def test_projection_backprojection_round_trip(cfg: CameraConfig) -> None:
    cam = Camera(cfg)
    rng = np.random.default_rng(1)
    xy = np.column_stack((rng.uniform(0.8, 40.0, 500), rng.uniform(-10.0, 10.0, 500)))
    uv, _ = cam.ground_to_image(xy)
    back, valid = cam.image_to_ground(uv)
    assert valid.all()
    np.testing.assert_allclose(back, xy, rtol=0, atol=1e-9)
    # and image -> ground -> image for every pixel below the horizon
    dist = cam.ground_distance_map()
    vv, uu = np.nonzero(np.isfinite(dist))
    pix = np.column_stack((uu, vv)).astype(float)
    g, valid = cam.image_to_ground(pix)
    assert valid.all()
    again, _ = cam.ground_to_image(g)
    np.testing.assert_allclose(again, pix, atol=1e-6)


def test_sky_pixels_are_not_ground() -> None:
    cam = Camera()
    _, valid = cam.image_to_ground([[160.0, 10.0], [160.0, 190.0]])
    assert list(valid) == [False, True]
    dist = cam.ground_distance_map()
    assert np.isinf(dist[:99]).all() and np.isfinite(dist[102:]).all()
    assert dist[-1].min() == pytest.approx(0.055 + 0.54 * cam.K[1, 1] / (199 - cam.K[1, 2]), rel=1e-6)


def test_letterboxed_camera_is_consistent_with_resizing() -> None:
    cam = Camera()
    r, px, py = 0.6, 0, 4
    lb = cam.letterboxed(r, px, py, 192, 128)
    xy = np.array([[3.0, 0.5], [10.0, -2.0]])
    uv, _ = cam.ground_to_image(xy)
    uv2, _ = lb.ground_to_image(xy)
    # pixel-centre convention of cv2.resize: u' = r (u + 1/2) - 1/2 + pad
    np.testing.assert_allclose(uv2[:, 0], r * (uv[:, 0] + 0.5) - 0.5 + px, atol=1e-9)
    np.testing.assert_allclose(uv2[:, 1], r * (uv[:, 1] + 0.5) - 0.5 + py, atol=1e-9)


def test_randomisation_is_seeded_and_bounded() -> None:
    rnd = CameraRandomisation()
    a = rnd.sample(CameraConfig(), np.random.default_rng(3))
    b = rnd.sample(CameraConfig(), np.random.default_rng(3))
    assert a == b
    for i in range(50):
        c = rnd.sample(CameraConfig(), np.random.default_rng(i))
        assert abs(c.mount_height - 0.54) <= rnd.height_m + 1e-12
        assert abs(c.pitch) <= rnd.pitch_rad + 1e-12
        assert abs(c.roll) <= rnd.roll_rad + 1e-12
        assert abs(c.fx / 377.374 - 1) <= rnd.focal_rel + 1e-12


@pytest.mark.parametrize("bad", [dict(width=0), dict(mount_height=-0.1), dict(pitch=1.0), dict(fx=-1.0),
                                 dict(roll=float("nan")), dict(height=10.5)])
def test_invalid_config_raises(bad: dict) -> None:
    with pytest.raises(ConfigError):
        CameraConfig(**bad)
    with pytest.raises(ConfigError):
        CameraRandomisation(height_m=-1.0)
