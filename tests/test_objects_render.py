"""World objects in the camera: no-object identity, occlusion, labels consistent with boxes, validation."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cv2")

from lanenav_gym.camera.objects import LABEL_OBJECT, check_objects  # noqa: E402
from lanenav_gym.camera.render import LABEL_LINE, Effects, Renderer  # noqa: E402
from lanenav_gym.errors import ConfigError  # noqa: E402
from lanenav_gym.perception.scenes import FrameSampler, ObjectSampling, stadium_track  # noqa: E402
from lanenav_gym.world.objects import OBJECT_CLASSES, class_id  # noqa: E402


@pytest.fixture(scope="module")
def track():
    return stadium_track()


@pytest.fixture(scope="module")
def renderer(track):
    return Renderer(track, seed=0)


def _pose(track, s: float, e: float = 0.0) -> np.ndarray:
    x, y, h = track.pose_at(np.array([s]), np.array([e]))
    return np.array([x[0], y[0], h[0]])


def _obj(track, s: float, e: float, name: str, yaw: float = 0.0) -> list[float]:
    c = OBJECT_CLASSES[class_id(name)]
    x, y, h = track.pose_at(np.array([s]), np.array([e]))
    return [x[0], y[0], h[0] + yaw, c.length_m, c.width_m, c.height_m, float(class_id(name))]


def test_no_objects_is_bit_identical(track, renderer) -> None:
    pose = _pose(track, 10.0, 0.2)
    for fx in (Effects.none(), Effects.default(), Effects.domain_randomisation()):
        a = renderer.render(pose, np.random.default_rng(5), fx)
        b = renderer.render(pose, np.random.default_rng(5), fx, objects=None)
        c = renderer.render(pose, np.random.default_rng(5), fx, objects=np.zeros((0, 7)))
        for f in (b, c):
            assert np.array_equal(a.image, f.image) and np.array_equal(a.label, f.label)
        assert b.objects is None and c.objects is not None and len(c.objects.boxes) == 0
        assert c.objects.drivable.any()  # the road is drivable
    # objects off to the side / behind the camera change nothing either
    far = np.array([_obj(track, 0.0, 40.0, "cone")])
    d = renderer.render(pose, np.random.default_rng(5), Effects.default(), objects=far)
    e = renderer.render(pose, np.random.default_rng(5), Effects.default())
    assert np.array_equal(d.image, e.image) and len(d.objects.boxes) == 0


def test_every_shape_is_drawn_and_labelled(track, renderer) -> None:
    pose = _pose(track, 10.0)
    objs = np.array([_obj(track, 16.0, -1.0, "cone"), _obj(track, 18.0, 1.2, "box"),
                     _obj(track, 22.0, 0.0, "robot"), _obj(track, 14.0, 1.5, "pedestrian"),
                     _obj(track, 20.0, 2.3, "signal")])
    fr = renderer.render(pose, np.random.default_rng(0), Effects.none(), objects=objs)
    ol = fr.objects
    assert sorted(ol.box_row.tolist()) == [0, 1, 2, 3, 4]
    assert np.array_equal(np.sort(ol.box_class), np.arange(5))
    base = renderer.render(pose, np.random.default_rng(0), Effects.none())
    for b, r in zip(ol.boxes.astype(int), ol.box_row):
        inside = ol.instance[b[1]:b[3], b[0]:b[2]] == r + 1
        # the box is the tight box of the object's pixels: each border row / column holds one of them
        assert inside[0].any() and inside[-1].any() and inside[:, 0].any() and inside[:, -1].any()
        # and the pixels changed there
        diff = np.abs(fr.image.astype(int) - base.image.astype(int)).sum(-1)[b[1]:b[3], b[0]:b[2]]
        assert (diff[inside] > 0).mean() > 0.5
    # labels consistent: instance, class map and the renderer's label map agree
    cov = ol.instance > 0
    assert np.array_equal(ol.classes[cov], objs[ol.instance[cov] - 1, 6].astype(np.uint8) + 1)
    assert np.array_equal(cov, ol.classes > 0)
    assert ((fr.label == LABEL_OBJECT) | (fr.label == 255))[cov].all()
    assert not (ol.drivable & cov).any()
    assert int(cov.sum()) == int(ol.box_pixels.sum())
    # lit lamp: red by default, green when asked
    sig = ol.instance == 5
    red = fr.image[sig]
    gr = renderer.render(pose, np.random.default_rng(0), Effects.none(), objects=objs, signal_green=True).image[sig]
    assert ((red[:, 0] > 200) & (red[:, 1] < 80)).any() and not ((gr[:, 0] > 200) & (gr[:, 1] < 80)).any()
    assert ((gr[:, 1] > 200) & (gr[:, 0] < 80)).any()


def test_objects_occlude_markings_and_each_other(track, renderer) -> None:
    pose = _pose(track, 10.0)
    # a box standing on the left lane line (+1.75 m) hides it
    box_on_line = np.array([_obj(track, 15.0, 1.75, "box")])
    base = renderer.render(pose, np.random.default_rng(0), Effects.none())
    fr = renderer.render(pose, np.random.default_rng(0), Effects.none(), objects=box_on_line)
    cov = fr.objects.instance > 0
    assert (base.label[cov] == LABEL_LINE).sum() > 5
    assert not (fr.label[cov] == LABEL_LINE).any()
    # a near box in front of a far robot on the same ray: the near one wins its pixels, in any input order
    near, far = _obj(track, 14.0, 0.0, "box"), _obj(track, 20.0, 0.0, "robot")
    for objs, near_row in ((np.array([near, far]), 0), (np.array([far, near]), 1)):
        ol = renderer.render(pose, np.random.default_rng(0), Effects.none(), objects=objs).objects
        u0, v0, u1, v1 = ol.boxes[list(ol.box_row).index(near_row)].astype(int)
        assert (ol.instance[v0:v1, u0:u1] == near_row + 1).mean() > 0.9


def test_object_validation() -> None:
    with pytest.raises(ConfigError, match="shape"):
        check_objects(np.zeros((2, 6)))
    bad = np.array([[0, 0, 0, 1, 1, 1, 9.0]])
    with pytest.raises(ConfigError, match="class ids"):
        check_objects(bad)
    with pytest.raises(ConfigError, match="> 0"):
        check_objects(np.array([[0, 0, 0, 0.0, 1, 1, 0]]))
    with pytest.raises(ConfigError, match="finite"):
        check_objects(np.array([[np.nan, 0, 0, 1, 1, 1, 0]]))
    with pytest.raises(ConfigError, match="class_weights"):
        ObjectSampling(class_weights=(1.0, 0.0))


def test_sampler_objects_are_seeded_and_on_the_road(track) -> None:
    sp = FrameSampler([track], effects="none", camera_pool=0, seed=1, objects=ObjectSampling(max_objects=5))
    a = [sp.sample(np.random.default_rng(7)) for _ in range(2)]
    b = sp.sample(np.random.default_rng(7))
    assert np.array_equal(a[0][0].image, b[0].image) and np.array_equal(a[0][4]["objects"], b[4]["objects"])
    rng = np.random.default_rng(3)
    n = 0
    for _ in range(20):
        fr, _, pose, s, tags = sp.sample(rng)
        o = tags["objects"]
        n += len(o)
        _, e, _ = track.project(o[:, :2])
        road = (e >= -track.road_right.max() - 1.0) & (e <= track.road_left.max() + 1.0)
        assert road.all()
        assert len(fr.objects.boxes) <= len(o)
    assert n > 20
