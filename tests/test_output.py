"""Output: H.264 MP4s at the control rate, RecordVideo, a sky-free camera overlay, one colour per controller,
full-width tables when piped, packaging metadata (py.typed, one version)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lanenav_gym.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def _ffmpeg_streams(path: Path) -> str:
    from lanenav_gym.video import probe

    return probe(path)


# ------------------------------------------------------------------ MP4 writing
def test_mp4_writer_is_h264_yuv420p_even_size_at_the_given_rate(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    from lanenav_gym.video import Mp4Writer

    rng = np.random.default_rng(0)
    with Mp4Writer(tmp_path / "sub" / "x.mp4", fps=50.0) as w:
        for _ in range(25):
            w.write(rng.integers(0, 255, (61, 83, 3), dtype=np.uint8))  # odd size: padded to 62 x 84
        with pytest.raises(ConfigError, match="differs from the first frame"):
            w.write(np.zeros((40, 40, 3), np.uint8))
    info = _ffmpeg_streams(tmp_path / "sub" / "x.mp4")
    assert "h264" in info and "yuv420p" in info and "84x62" in info and "50 fps" in info, info
    assert "Duration: 00:00:00.50" in info, info
    with pytest.raises(ConfigError, match="fps"):
        Mp4Writer(tmp_path / "y.mp4", fps=0.0)
    with pytest.raises(ConfigError, match="uint8 RGB"):
        Mp4Writer(tmp_path / "z.mp4", fps=10.0).write(np.zeros((4, 4), np.uint8))


def test_evaluate_video_covers_the_first_seconds_at_the_control_rate(tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    from lanenav_gym.cli import main

    mp4 = tmp_path / "v" / "lap.mp4"
    rc = main(["evaluate", "--speed", "2.0", "--video", str(mp4), "--video-seconds", "1.5",
               "--set", "max_time_s=3", "--set", "dt=0.04"])
    assert rc == 0 and f"wrote {mp4}" in capsys.readouterr().out
    info = _ffmpeg_streams(mp4)
    # dt = 0.04 s -> 25 frames per second, 1.5 s of the lap -> 38 frames (ffmpeg rounds the duration)
    assert "h264" in info and "25 fps" in info, info
    assert re.search(r"Duration: 00:00:01\.[45]\d", info), info


def test_record_video_wrapper_works_on_lanenav(tmp_path):
    pytest.importorskip("moviepy")
    import gymnasium as gym
    from gymnasium.wrappers import RecordVideo

    import lanenav_gym  # noqa: F401

    env = gym.make("LaneNav-v0", render_mode="rgb_array", max_time_s=0.5)
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda ep: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.array([1.0, 0.0], dtype=np.float32))
        done = term or trunc
    env.close()
    files = sorted((tmp_path / "videos").glob("*.mp4"))
    assert len(files) == 1 and files[0].stat().st_size > 0
    pytest.importorskip("imageio_ffmpeg")
    assert "h264" in _ffmpeg_streams(files[0])


# ------------------------------------------------------------------ camera overlay
def test_camera_overlay_never_paints_the_sky():
    pytest.importorskip("cv2")
    from lanenav_gym.envs.render import TopDownRenderer, render_frame
    from lanenav_gym.sim import SimConfig
    from lanenav_gym.sim.core import BatchSim

    sim = BatchSim(SimConfig(mode="vision", perception="classical", target_speed=1.5), 1)
    sim.seed(0)
    obs = sim.reset()
    sim.step(np.array([[1.5, 0.0]]))
    ex = sim.last.extras
    cam = ex["camera"]
    dist = cam.ground_distance_map()
    sky = ~np.isfinite(dist)
    far = np.isfinite(dist) & (dist > 20.0)      # beyond the pipeline's region of interest
    assert sky.any() and far.any() and (~sky).any()
    r = TopDownRenderer(sim.track, size_px=(cam.height, cam.height))  # camera view keeps its size
    ex["masks"][0] = np.ones((cam.height, cam.width), dtype=bool)   # a segmentation that says "all lane"
    frame = render_frame(r, sim, 0, None)
    view = frame[:, :cam.width]
    raw = sim.images[0]
    assert np.array_equal(view[sky], raw[sky])            # sky untouched
    assert np.array_equal(view[far], raw[far])            # and the haze at the horizon
    assert not np.array_equal(view[~sky], raw[~sky])      # the ground is tinted
    assert obs.shape == (1, 11)


# ------------------------------------------------------------------ colours
def test_one_colour_per_controller():
    import agents
    from lanenav_gym.plots import CONTROLLER_COLOURS, controller_colour

    for name in agents.names():
        assert name in CONTROLLER_COLOURS, name
    assert len(set(CONTROLLER_COLOURS.values())) == len(CONTROLLER_COLOURS)
    assert controller_colour("thesis v_t=2.0") == CONTROLLER_COLOURS["thesis"]
    assert controller_colour("thesis-as-printed") == CONTROLLER_COLOURS["thesis-as-printed"]
    assert controller_colour("ppo:runs/x/best_model.zip") == CONTROLLER_COLOURS["ppo"]
    assert controller_colour("my-own") == controller_colour("my-own")       # stable for unknown labels
    assert controller_colour("thesisX") not in CONTROLLER_COLOURS.values()   # a prefix needs a separator


# ------------------------------------------------------------------ tables
def test_tables_do_not_truncate_when_piped(tmp_path):
    """Through a pipe rich would fall back to 80 columns; the metrics table keeps every row whole."""
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    env["PYTHONPATH"] = str(ROOT)
    label = "pure-pursuit"
    out = subprocess.run([sys.executable, "-m", "lanenav_gym.cli", "evaluate", "--controller", label,
                          "--speed", "2.0", "--set", "max_time_s=2"],
                         capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = [ln for ln in out.stdout.splitlines() if "lines_seen_fraction" in ln]
    assert len(rows) == 1 and "2:" in rows[0] and "0:" in rows[0], out.stdout
    assert "…" not in out.stdout


# ------------------------------------------------------------------ packaging
def test_py_typed_and_one_version():
    import lanenav_gym

    assert (ROOT / "lanenav_gym" / "py.typed").is_file()
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in meta["project"] and "version" in meta["project"]["dynamic"]
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "lanenav_gym.__version__"}
    assert meta["project"]["license"] == "MIT"
    assert all((ROOT / f).is_file() for f in meta["project"]["license-files"])
    assert re.fullmatch(r"\d+\.\d+\.\d+", lanenav_gym.__version__)


# ------------------------------------------------------------------ clean exit
@pytest.mark.slow  # ~20-50 s: two spawned workers import the stack (make test-all runs it)
def test_reproduce_with_a_process_pool_exits_cleanly(tmp_path):
    """The command shuts its pool down: no 'Exception ignored' / OSError traceback at interpreter exit."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", "lanenav_gym.cli", "reproduce", "--mode", "preset",
                          "--controllers", "thesis", "pure-pursuit", "--speeds", "2.0", "--workers", "2",
                          "--out", str(tmp_path / "r")], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr and "Exception ignored" not in out.stderr, out.stderr
    assert (tmp_path / "r" / "table.md").is_file()
