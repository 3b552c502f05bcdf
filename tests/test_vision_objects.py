"""Vision mode with world objects (issue 12): the camera frames show the world's objects, and the detection
obstacle sensor (``SimConfig(obstacle_sensor="detect")``) fills the obstacle part from them."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cv2")

from lanenav_gym.errors import ConfigError  # noqa: E402
from lanenav_gym.sim import SimConfig  # noqa: E402
from lanenav_gym.sim.core import BatchSim  # noqa: E402
from lanenav_gym.tracks import load  # noqa: E402
from lanenav_gym.world.scenario import ObjectSpec, Scenario  # noqa: E402

CONE_AHEAD_M = 7.0


def _cone():
    tr = load("ai-formula")
    return Scenario("one-cone", (ObjectSpec("cone", s=float(tr.start_s) + CONE_AHEAD_M, offset_m=0.3),))


def _sim(obstacles, sensor="truth", effects="default"):
    cfg = SimConfig(mode="vision", perception="oracle", obstacles=obstacles, obstacle_sensor=sensor,
                    target_speed=1.0, effects=effects)
    sim = BatchSim(cfg, 1)
    sim.seed(3)
    sim.reset()
    return sim


def _robot_frame(sim, xy):
    x, y, phi = sim.pose[0]
    c, s = np.cos(phi), np.sin(phi)
    dx, dy = xy[0] - x, xy[1] - y
    return np.array([c * dx + s * dy, -s * dx + c * dy])


def test_cone_in_view_changes_the_frame_where_its_label_is():
    # no effects: the row generators (which the world's layout draws also advance) do not enter the picture
    with_cone, without = _sim(_cone(), effects="none"), _sim(None, effects="none")
    for k in range(3):   # the reset frame, then frames captured in steps
        if k:
            with_cone.step(np.array([[1.0, 0.0]]))
            without.step(np.array([[1.0, 0.0]]))
        a, b = with_cone.images[0], without.images[0]
        labels = with_cone.last.extras["objects"][0]
        assert labels.boxes.shape == (1, 4) and labels.box_class.tolist() == [0]   # the cone, class 0
        u0, v0, u1, v1 = labels.boxes[0].astype(int)
        diff = (a != b).any(axis=2)
        assert diff[v0:v1, u0:u1].sum() >= 0.5 * labels.box_pixels[0]
        # the cone's pixels are the class map's, and nothing changes far from its box
        assert (labels.classes[diff] == 1).mean() > 0.5
        far = np.ones_like(diff)
        far[max(v0 - 3, 0):v1 + 3, max(u0 - 3, 0):u1 + 3] = False
        assert not diff[far].any()
        assert with_cone.last.extras["frames"] is not None


def test_frames_without_objects_are_bit_identical():
    """A world whose objects are all out of view (a cone behind the robot) and no world at all: the same
    frames, bit for bit, at reset and after steps."""
    tr = load("ai-formula")
    behind = Scenario("behind", (ObjectSpec("cone", s=(float(tr.start_s) - 5.0) % float(tr.length), offset_m=0.0),))
    a, b = _sim(behind, effects="none"), _sim(None, effects="none")
    for k in range(3):
        if k:
            a.step(np.array([[1.0, 0.0]]))
            b.step(np.array([[1.0, 0.0]]))
        assert a.last.extras["objects"][0].boxes.shape[0] == 0
        assert np.array_equal(a.images, b.images)


def test_stage_with_default_effects_draws_only_the_objects():
    """The vision stage itself, default effects, same generator seeds: no objects (None or an empty (0, 7)
    array) gives the frame bit for bit; a cone changes only the pixels around its box."""
    sim = _sim(_cone(), effects="default")
    st, pose, s = sim.perception, sim.pose[:1].copy(), sim.s[:1].copy()

    def frame(**kw):
        res = st.observe(sim.track, pose, s, [np.random.default_rng(5)], **kw)
        return res.image[0], res.extras

    plain, _ = frame()
    empty, _ = frame(objects=np.zeros((1, 0, 7)), signal_green=np.zeros((1, 0), bool))
    assert np.array_equal(plain, empty)
    cone, ex = frame(**sim.world.camera_objects(np.array([0]), np.array([0.0])))
    u0, v0, u1, v1 = ex["objects"][0].boxes[0].astype(int)
    diff = (cone != plain).any(axis=2)
    assert diff[v0:v1, u0:u1].any()
    far = np.ones_like(diff)
    far[max(v0 - 3, 0):v1 + 3, max(u0 - 3, 0):u1 + 3] = False
    assert not diff[far].any()


def test_signal_lamp_follows_the_world():
    sc = Scenario("sig", (ObjectSpec("signal", red_s=6.0, green_s=10.0),))
    sim = _sim(sc)
    kw = sim.world.camera_objects(np.array([0]), np.array([0.0]))
    red = sim.world.scene[0, 1] > 0
    assert kw["objects"].shape == (1, 1, 7)
    assert bool(kw["signal_green"][0, 0]) == (not red)


def test_detect_needs_vision_and_obstacles():
    with pytest.raises(ConfigError, match="obstacle_sensor"):
        SimConfig(mode="preset", obstacles="cones", obstacle_sensor="detect")
    with pytest.raises(ConfigError, match="obstacle_sensor"):
        SimConfig(mode="vision", obstacle_sensor="detect")
    with pytest.raises(ConfigError, match="obstacle_sensor"):
        SimConfig(mode="vision", obstacles="cones", obstacle_sensor="radar")
    with pytest.raises(ConfigError, match="obstacle_sensor"):
        SimConfig(mode="vision", obstacles="cones", obs="image", obstacle_sensor="detect")


def test_detection_sensor_finds_the_near_cone():
    pytest.importorskip("torch")
    sim = _sim(_cone(), sensor="detect")
    assert type(sim.world.sensor).__name__ == "VisionObstacleSensor"
    for k in range(20):
        sim.step(np.array([[1.0, 0.0]]))
        ob = sim.world.obstacles[0]
        true = _robot_frame(sim, sim.world.objects[0, 0, :2])
        assert ob[0, 6] == 1.0, f"step {k}: the cone {true} m ahead is not detected"
        assert np.hypot(*(ob[0, :2] - true)) < 1.5
        assert ob[0, 5] == 0.0   # class cone
        assert abs(ob[0, 8] - ob[0, 0]) < 0.5 and abs(ob[0, 9] - 0.3) < 0.7   # ds ~ x on a straight, d ~ offset


def test_one_detection_per_place():
    pytest.importorskip("torch")
    from lanenav_gym.perception.obstacle_sensor import _one_per_place

    # x, y, length, width, class, score: a box seen as box (0.6) and robot (0.8), and a cone 2 m away
    d = np.array([[10.0, 1.0, 0.5, 0.5, 1, 0.6], [10.2, 1.1, 1.0, 0.7, 2, 0.8], [12.0, 1.0, 0.3, 0.3, 0, 0.4]])
    assert _one_per_place(d)[:, 4].tolist() == [2, 0]
