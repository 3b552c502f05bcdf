"""Renderer: determinism, label map against the marking geometry, effects switches, long-track memory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("cv2")

from lanenav_gym.camera import Camera, CameraConfig  # noqa: E402
from lanenav_gym.camera.render import (LABEL_BG, LABEL_IGNORE, LABEL_LINE, LABEL_ZEBRA, Effects,  # noqa: E402
                                       RenderConfig, Renderer)
from lanenav_gym.errors import ConfigError  # noqa: E402
from lanenav_gym.perception.scenes import stadium_track  # noqa: E402


@pytest.fixture(scope="module")
def track():
    return stadium_track()


@pytest.fixture(scope="module")
def renderer(track):
    return Renderer(track, seed=0)


def _pose(track, s: float, e: float = 0.0, dpsi: float = 0.0) -> np.ndarray:
    x, y, h = track.pose_at(np.array([s]), np.array([e]))
    return np.array([x[0], y[0], h[0] + dpsi])


def _label_at(frame, camera: Camera, track, pose, s: np.ndarray, d: float) -> np.ndarray:
    """Label values at the projections of the track points (s, d)."""
    x, y, _ = track.pose_at(s, np.full(s.shape, d))
    c, sn = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = x - pose[0], y - pose[1]
    uv, ok = camera.ground_to_image(np.column_stack((c * dx + sn * dy, -sn * dx + c * dy)))
    u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    inside = ok & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    return frame.label[v[inside], u[inside]]


def test_output_format(renderer, track) -> None:
    fr = renderer.render(_pose(track, 10.0))
    assert fr.image.shape == (200, 320, 3) and fr.image.dtype == np.uint8
    assert fr.label.shape == (200, 320) and fr.label.dtype == np.uint8
    assert set(np.unique(fr.label)) <= {LABEL_BG, LABEL_LINE, 2, 3, LABEL_IGNORE}
    assert (fr.label[:90] == LABEL_IGNORE).all()  # sky
    assert (fr.label[150:] != LABEL_IGNORE).all()  # near ground


def test_same_seed_same_image(renderer, track) -> None:
    fx = Effects.domain_randomisation()
    p = _pose(track, 25.0, 0.3, 0.05)
    a = renderer.render(p, np.random.default_rng(7), fx)
    b = renderer.render(p, np.random.default_rng(7), fx)
    c = renderer.render(p, np.random.default_rng(8), fx)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.label, b.label)
    assert not np.array_equal(a.image, c.image)
    # a second renderer with the same scene seed draws the same world
    r2 = Renderer(track, seed=0)
    d = r2.render(p, np.random.default_rng(7), fx)
    assert np.array_equal(a.image, d.image)


def test_label_map_matches_marking_geometry(renderer, track) -> None:
    w = track.lane_width
    s0 = 60.0 + 2 * np.pi * 20.0 / 2 + 5.0  # on the return straight: solid lines, no zebra
    pose = _pose(track, s0, 0.2, 0.03)
    fr = renderer.render(pose, effects=Effects.none())
    ahead = s0 + np.linspace(2.0, 14.0, 60)
    for d in (w / 2, -w / 2):  # ego lane lines: painted
        lab = _label_at(fr, renderer.camera, track, pose, ahead, d)
        assert lab.size > 30 and np.mean(lab == LABEL_LINE) > 0.95
    for d in (0.0, -w, w / 2 + 0.6):  # lane centres and the verge: no paint
        lab = _label_at(fr, renderer.camera, track, pose, ahead, d)
        assert lab.size > 20 and np.all(lab == LABEL_BG)


def test_dashes_measured_along_the_line(renderer, track) -> None:
    w = track.lane_width
    pose = _pose(track, 0.5)
    fr = renderer.render(pose, effects=Effects.none())
    on = _label_at(fr, renderer.camera, track, pose, np.array([2.5, 9 + 2.5]), -w / 2)   # dash centres
    off = _label_at(fr, renderer.camera, track, pose, np.array([7.0, 16.0]), -w / 2)     # gap centres
    assert np.all(on == LABEL_LINE) and np.all(off == LABEL_BG)


def test_zebra_bars_are_labelled_and_not_lines(renderer, track) -> None:
    pose = _pose(track, 34.0)
    fr = renderer.render(pose, effects=Effects.none())
    z = track.markings.zebras[0]
    d_bar = z.bars()[4]
    lab = _label_at(fr, renderer.camera, track, pose, np.linspace(40.5, 43.5, 10), 0.5 * sum(d_bar))
    assert np.all(lab == LABEL_ZEBRA)
    img_bar = fr.image[fr.label == LABEL_ZEBRA].mean()
    img_road = fr.image[(fr.label == LABEL_BG)[:, :] & (np.arange(200)[:, None] > 150)].mean()
    assert img_bar > img_road + 60  # painted white on dark asphalt


def test_effects_switch_and_pitched_camera(track) -> None:
    p = _pose(track, 12.0)
    base = Renderer(track, effects=Effects.none())
    a = base.render(p)
    fx = dataclasses.replace(Effects.none(), p_noise=1.0, noise_sigma=(6.0, 6.0))
    b = base.render(p, np.random.default_rng(0), fx)
    assert np.array_equal(a.label, b.label)
    diff = b.image.astype(int) - a.image.astype(int)
    assert 3.0 < diff.std() < 9.0
    g = base.render(p, np.random.default_rng(0), Effects.preset("glare"))
    assert g.info.get("glare") and g.image.mean() > a.image.mean()
    pitched = Renderer(track, camera=CameraConfig(pitch=0.1), effects=Effects.none()).render(p)
    # looking down moves the horizon up: fewer sky rows
    assert (pitched.label == LABEL_IGNORE).sum() < (a.label == LABEL_IGNORE).sum()


def test_long_circuit_memory_is_bounded() -> None:
    from lanenav_gym.track.core import Track
    from lanenav_gym.track.markings import LineMarking, Markings

    R = 1000.0  # 6.3 km circle
    n = 62832
    th = np.arange(n) * (2 * np.pi / n)
    xy = np.column_stack((R * np.sin(th), R - R * np.cos(th)))
    mk = Markings(lines=(LineMarking(1.75), LineMarking(-1.75, 0.15, 0.0, 0.0, "dashed", 5.0, 4.0),
                         LineMarking(-5.25)))
    tr = Track("circle", xy, th, np.full(n, 1 / R), length=2 * np.pi * R, road_left=3.0, road_right=6.5,
               markings=mk)
    rd = Renderer(tr, effects=Effects.none())
    assert rd.scene.nbytes < 100e6
    x, y, h = tr.pose_at(np.array([3000.0]))
    fr = rd.render(np.array([x[0], y[0], h[0]]))
    assert (fr.label == LABEL_LINE).sum() > 500


def test_render_config_validation() -> None:
    with pytest.raises(ConfigError):
        RenderConfig(fog_start=50.0, fog_end=10.0)
    with pytest.raises(ConfigError):
        RenderConfig(asphalt=(300, 0, 0))
    with pytest.raises(ConfigError):
        Effects(p_glare=1.5)
    with pytest.raises(ConfigError):
        Effects.preset("sunny")
