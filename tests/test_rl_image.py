"""Image observations: CnnPolicy PPO training in vision mode, downscaling, loading, act(), shape errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytestmark = pytest.mark.torch  # one torch thread, seed 0 (tests/conftest.py)

import agents  # noqa: E402
from agents.rl import SB3ImagePolicy, SB3Policy, downscale_images, downscaled_shape  # noqa: E402
from agents.sb3_vec_env import unit_to_physical  # noqa: E402
from agents.train import TrainConfig, train, wrap_image_env  # noqa: E402
from lanenav_gym.envs.lanenav import LaneNavEnv  # noqa: E402
from lanenav_gym.errors import ConfigError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FRAME = (200, 320, 3)   # the vision camera's full frame
CAM = (80, 128, 3)      # the image observation of TINY (image_size (128, 80): the road part of FRAME)
#: float32 network outputs: batch layout and thread count change the last bits (~1e-7 relative); allow
#: a few hundred ulps, far below any real difference in an action (0.6-1.75 m/s, +-0.4 rad/s)
F32 = 1e-5
#: a tiny CPU-friendly run: 80 x 128 image observations downscaled to 40 x 64, no frame stack, 2 envs,
#: 2 PPO updates of 128 steps
TINY = dict(algo="ppo", mode="vision", obs="image", perception="oracle", speed=1.5, timesteps=256, n_envs=2,
            image_downscale=2, image_size=(128, 80), frame_stack=1, train_tracks=("random:1",), eval_freq=10**6, checkpoint_freq=10**6,
            hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 2}, progress_bar=False, seed=3)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("img") / "run"
    summary = train(out=out, **TINY)
    return out, summary


@pytest.fixture(scope="module")
def frames():
    """Real image observations (N=3, 80, 128, 3) uint8 from the vision env, a few steps apart."""
    env = LaneNavEnv(mode="vision", perception="oracle", obs="image", track="random:2", target_speed=1.5,
                     image_width=128, image_height=80)
    o, _ = env.reset(seed=1)
    out = [o]
    for k in range(2):
        for _ in range(20):
            o, *_ = env.step(np.array([1.2, 0.1 * (k + 1)]))
        out.append(o)
    return np.stack(out)


# ---------------------------------------------------------------------------------------------- downscaling
def test_downscale_block_mean_and_grayscale():
    x = np.zeros((1, 4, 6, 3), np.uint8)
    x[0, :2, :2] = [10, 20, 30]
    x[0, 0, 0] = [14, 24, 34]  # block mean (14 + 3*10)/4 = 11
    y = downscale_images(x, 2)
    assert y.shape == (1, 2, 3, 3) and y.dtype == np.uint8
    np.testing.assert_array_equal(y[0, 0, 0], [11, 21, 31])
    np.testing.assert_array_equal(y[0, 1:, :], 0)
    g = downscale_images(np.full((2, 4, 4, 3), [255, 0, 0], np.uint8), 4, grayscale=True)
    assert g.shape == (2, 1, 1, 1) and int(g[0, 0, 0, 0]) == round(0.299 * 255)
    np.testing.assert_array_equal(downscale_images(x, 1), x)
    assert downscaled_shape(FRAME, 4, False) == (50, 80, 3)
    assert downscaled_shape(FRAME, 5, True) == (40, 64, 1)
    with pytest.raises(ConfigError, match="must divide the camera image size 200 x 320"):
        downscaled_shape(FRAME, 3, False)
    with pytest.raises(ConfigError, match="integer >= 1"):
        downscaled_shape(FRAME, 0, False)


def test_training_wrapper_matches_downscale_images():
    """The training env's observation is downscale_images of the env's camera frame; actions are [-1, 1]."""
    raw = LaneNavEnv(mode="vision", perception="oracle", obs="image", track="random:1", target_speed=1.5)
    wrapped = wrap_image_env(LaneNavEnv(mode="vision", perception="oracle", obs="image", track="random:1",
                                        target_speed=1.5), 4, False)
    o_raw, _ = raw.reset(seed=5)
    o_w, _ = wrapped.reset(seed=5)
    assert o_raw.shape == (64, 128, 3) and o_w.shape == (16, 32, 3) and wrapped.observation_space.shape == (16, 32, 3)
    np.testing.assert_array_equal(o_w, downscale_images(o_raw[None], 4)[0])
    assert o_raw.std() > 5.0  # a real rendered scene, not a blank frame
    a = np.array([0.2, -0.5], np.float32)
    u = unit_to_physical(a, 1.5, 0.6, 0.25, 0.4)[0]
    o_raw, *_ = raw.step(u)
    o_w, *_ = wrapped.step(a)
    np.testing.assert_array_equal(o_w, downscale_images(o_raw[None], 4)[0])


# ---------------------------------------------------------------------------------------------- config
@pytest.mark.parametrize("kw, msg", [
    ({"mode": "preset"}, "needs mode='vision'"),
    ({"algo": "sac"}, "algo='ppo'"),
    ({"speed_range": (1.0, 2.0)}, "one target speed"),
    ({"image_downscale": 3}, "must divide"),
    ({"image_downscale": 2.0}, "integer"),
    ({"perception": "yolo"}, "perception must be one of"),
    ({"grayscale": "yes"}, "grayscale"),
    ({"obs": "dict"}, "obs must be one of"),
])
def test_train_config_rejects_bad_image_options(kw, msg):
    base = {"mode": "vision", "obs": "image"}
    with pytest.raises(ConfigError, match=msg):
        TrainConfig(**dict(base, **kw))


def test_train_config_defaults():
    assert TrainConfig(mode="vision", obs="image").perception == "oracle"
    assert TrainConfig(mode="vision").perception == "net"
    assert TrainConfig().obs == "vector"


# ---------------------------------------------------------------------------------------------- train + load
def test_image_training_writes_cnn_model_and_metadata(run):
    out, summary = run
    assert summary["num_timesteps"] >= TINY["timesteps"]
    for name in ("final_model.zip", "best_model.zip", "final_model.json", "train_config.json"):
        assert (out / name).is_file(), name
    assert not (out / "final_model_vecnormalize.pkl").exists()  # images: no VecNormalize
    meta = json.loads((out / "final_model.json").read_text())
    ob = meta["observation"]
    assert ob["kind"] == "image" and ob["camera_shape"] == list(CAM) and ob["shape"] == [40, 64, 3]
    assert ob["downscale"] == 2 and ob["grayscale"] is False and ob["perception"] == "oracle"
    assert meta["action"]["v_t"] == 1.5 and meta["vecnormalize"] is False
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    model = PPO.load(str(out / "final_model.zip"), device="cpu")
    assert isinstance(model.policy, ActorCriticCnnPolicy)
    assert model.observation_space.shape == (3, 40, 64)  # channel-first after VecTransposeImage


def test_load_image_policy_and_act(run, frames):
    out, _ = run
    pol = agents.make(f"ppo:{out / 'final_model.zip'}")
    assert isinstance(pol, SB3ImagePolicy) and pol.obs_kind == "image"
    assert pol.camera_shape == CAM and pol.image_shape == (40, 64, 3) and pol.target_speed == 1.5
    u = pol.act(frames)
    assert u.shape == (3, 2) and u.dtype == np.float64 and np.isfinite(u).all()
    assert (u[:, 0] >= 0.6 - 1e-12).all() and (u[:, 0] <= 1.5 + 0.25 + 1e-12).all()
    assert (np.abs(u[:, 1]) <= 0.4 + 1e-12).all()
    np.testing.assert_allclose(pol.act(frames[1]), u[1], rtol=F32, atol=F32)  # single frame -> (2,)
    assert pol.act(frames[1]).shape == (2,)
    # equals SB3's predict after the same preprocessing (downscale, HWC -> CHW), mapped with v_t = 1.5
    x = downscale_images(frames, 2).transpose(0, 3, 1, 2)
    a, _ = pol.model.predict(x, deterministic=True)
    np.testing.assert_allclose(u, unit_to_physical(a, 1.5, 0.6, 0.25, 0.4), rtol=F32, atol=F32)
    # the target speed sets the speed bound: v_t = 1.0 shrinks v's range
    u1 = pol.act(frames, target_speed=1.0)
    np.testing.assert_allclose(u1, unit_to_physical(a, 1.0, 0.6, 0.25, 0.4), rtol=F32, atol=F32)
    # SB3-style predict and dict observations
    np.testing.assert_allclose(pol.predict(frames)[0], u, rtol=F32, atol=F32)
    np.testing.assert_allclose(pol.act({"vector": np.zeros(11), "image": frames[0]}), u[0], rtol=F32, atol=F32)


def test_image_policy_drives_the_env(run):
    out, _ = run
    pol = agents.make(f"ppo:{out / 'best_model.zip'}")
    env = LaneNavEnv(mode="vision", perception="oracle", obs="image", track="random:3", target_speed=1.5,
                     image_width=128, image_height=80)
    o, _ = env.reset(seed=0)
    for _ in range(10):
        o, r, term, trunc, info = env.step(pol.act(o))
        assert np.isfinite(r) and not info["action_clipped"]
        if term or trunc:
            break


def test_shape_mismatch_errors(run, frames):
    out, _ = run
    img = agents.make(f"ppo:{out / 'final_model.zip'}")
    with pytest.raises(ValueError, match=r"image model .*\(80, 128, 3\).*got shape \(11,\)"):
        img.act(np.zeros(11, np.float32))
    with pytest.raises(ValueError, match=r"got shape \(4, 11\)"):
        img.act(np.zeros((4, 11), np.float32))
    with pytest.raises(ValueError, match=r"\(80, 128, 3\).*got shape \(2, 40, 64, 3\)"):
        img.act(downscale_images(frames[:2], 2))  # already downscaled frames are not camera frames
    with pytest.raises(ValueError, match="uint8"):
        img.act(frames.astype(np.float32))
    vec = agents.make("ppo")  # the shipped vector model
    assert isinstance(vec, SB3Policy) and not isinstance(vec, SB3ImagePolicy) and vec.obs_kind == "vector"
    with pytest.raises(ValueError, match=r"vector model .*\(11,\) or \(N, 11\), got shape \(3, 80, 128, 3\)"):
        vec.act(frames)
    with pytest.raises(ValueError, match=r"got shape \(80, 128, 3\)"):
        vec.act(frames[0])


def test_incomplete_image_metadata_is_rejected(run, tmp_path):
    import shutil

    out, _ = run
    shutil.copyfile(out / "final_model.zip", tmp_path / "m.zip")
    meta = json.loads((out / "final_model.json").read_text())
    meta["observation"]["shape"] = [50, 80, 3]  # inconsistent with downscale 5
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match=r"network shape \(40, 64, 3\), metadata says \(50, 80, 3\)"):
        agents.make(f"ppo:{tmp_path / 'm.zip'}")
    del meta["observation"]["downscale"]
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match="incomplete image observation layout"):
        agents.make(f"ppo:{tmp_path / 'm.zip'}")


# ---------------------------------------------------------------------------------------------- slow: CLI, resume, eval
@pytest.mark.slow
def test_cli_image_training_resume_and_grayscale(tmp_path):
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "lanenav_gym.cli", "train", "--algo", "ppo", "--mode", "vision", "--obs", "image",
           "--perception", "classical", "--speed", "1.5", "--timesteps", "128", "--n-envs", "2",
           "--image-size", "128", "80", "--image-downscale", "4", "--grayscale", "--frame-stack", "3",
           "--tracks", "random:1",
           "--eval-freq", "100000", "--episode-time", "2", "--checkpoint-freq", "64", "--hp", "n_steps=64",
           "--hp", "batch_size=64", "--hp", "n_epochs=1", "--no-progress", "--out", str(out)]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "trained ppo 0 -> 128 steps" in res.stdout
    meta = json.loads((out / "best_model.json").read_text())
    assert meta["observation"]["shape"] == [20, 32, 1] and meta["observation"]["perception"] == "classical"
    assert meta["observation"]["frame_stack"] == 3
    pol = agents.make(f"ppo:{out / 'best_model.zip'}")
    assert pol.obs_kind == "image" and pol.image_shape == (20, 32, 1) and pol.frame_stack == 3
    assert pol.act(np.zeros(CAM, np.uint8)).shape == (2,)
    res = subprocess.run([sys.executable, "-m", "lanenav_gym.cli", "train", "--resume", str(out), "--timesteps",
                          "256", "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "128 -> 256 steps" in res.stdout


def test_ppo_pixels_agent_stacks_frames_like_vecframestack(tmp_path):
    """A frame-stacked image model loaded as ``ppo-pixels:PATH`` keeps SB3 VecFrameStack's stack per row
    (zeros after a reset, newest frame last) and cuts full camera frames to its road crop."""
    from lanenav_gym.perception.vision import road_images

    out = tmp_path / "fs"
    train(out=out, **dict(TINY, image_downscale=1, image_size=(64, 32), frame_stack=2, timesteps=64, n_envs=1,
                          hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1}))
    pol = agents.make(f"ppo-pixels:{out / 'final_model.zip'}")
    assert pol.name == "ppo-pixels" and pol.frame_stack == 2 and pol.camera_shape == (32, 64, 3)
    env = LaneNavEnv(mode="vision", perception="oracle", obs="image", image_width=64, image_height=32,
                     track="random:2", target_speed=1.5)
    o, _ = env.reset(seed=4)
    seen = [np.zeros_like(o), o]
    for k in range(4):
        stack = np.concatenate(seen[-2:], axis=-1).transpose(2, 0, 1)[None]
        a, _ = pol.model.predict(stack, deterministic=True)
        u = pol.act(o)
        np.testing.assert_allclose(u, unit_to_physical(a, 1.5, 0.6, 0.25, 0.4)[0], rtol=F32, atol=F32)
        o, *_ = env.step(u)
        seen.append(o)
    pol.reset()
    first = pol.act(seen[1])
    a, _ = pol.model.predict(np.concatenate([np.zeros_like(o), seen[1]], -1).transpose(2, 0, 1)[None],
                             deterministic=True)
    np.testing.assert_allclose(first, unit_to_physical(a, 1.5, 0.6, 0.25, 0.4)[0], rtol=F32, atol=F32)
    # a full 200 x 320 camera frame is cut to the road crop the model was trained on
    sim = LaneNavEnv(mode="vision", perception="oracle", track="random:2").sim
    frame = sim.perception._renderer(sim.track).render(sim.pose[0]).image
    assert frame.shape == FRAME
    pol.reset()
    u_full = pol.act(frame)
    pol.reset()
    np.testing.assert_allclose(u_full, pol.act(road_images(frame[None], (64, 32), 0.44)[0]), rtol=F32, atol=F32)
    with pytest.raises(ConfigError, match="needs an image model"):
        agents.make("ppo-pixels:" + str(ROOT / "agents" / "models" / "ppo_lanenav.zip"))


def test_shipped_pixel_policy_loads():
    pol = agents.make("ppo-pixels")
    assert isinstance(pol, SB3ImagePolicy) and pol.obs_kind == "image" and pol.name == "ppo-pixels"
    assert pol.camera_shape == (32, 64, 3) and pol.frame_stack == 2 and pol.grayscale
    assert (ROOT / "agents" / "models" / "ppo_pixels.zip").stat().st_size < 5 * 2**20
    u = pol.act(np.zeros((2,) + FRAME, np.uint8))     # full camera frames are cut to the road crop
    assert u.shape == (2, 2) and np.isfinite(u).all()
