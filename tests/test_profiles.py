"""Robot profiles: the built-ins, TOML validation, and how SimConfig / make_config / gym / CLI use them."""

import dataclasses
import json

import gymnasium as gym
import pytest

import lanenav_gym  # noqa: F401
from lanenav_gym import profiles
from lanenav_gym.cli import main
from lanenav_gym.envs.lanenav import make_config
from lanenav_gym.errors import ConfigError
from lanenav_gym.robot import DiffDriveParams
from lanenav_gym.sim import SimConfig
from lanenav_gym.sim.timing import SensorParams, TimingParams

#: the shipped field profile's yaw-rate time constant [s] (calibrated: read it, do not hard-code it)
FIELD_TAU = profiles.load("field").values["robot.yaw_time_constant_s"]


def test_builtins_and_ideal_is_the_dataclass_defaults():
    assert {"ideal", "field"} <= set(profiles.names())
    ideal = profiles.load("ideal")
    assert ideal.values == {k: d for k, (d, _) in profiles.parameters().items()}
    cfg = SimConfig(profile="ideal")
    assert cfg.robot == DiffDriveParams() and cfg.timing == TimingParams() and cfg.sensors == SensorParams()
    assert (cfg.dt, cfg.v_min, cfg.omega_max) == (0.02, 0.6, 0.4)


def test_field_profile_names_every_parameter_with_unit_source_and_ranges():
    field = profiles.load("field")
    data = profiles.tomllib.loads((profiles._DIR / "field.toml").read_text())
    named = {f"{sec}.{k}" for sec in profiles.SECTIONS for k in data.get(sec, {})}
    assert named == set(profiles.parameters())          # the file names every parameter
    for sec in profiles.SECTIONS:
        for key, entry in data[sec].items():
            assert isinstance(entry, dict) and entry.get("unit") and entry.get("source"), f"{sec}.{key}"
    for name, src in field.sources.items():
        if src.startswith("guess") and name != "sim.v_min":
            assert name in field.ranges, f"{name} is a guess without a range"
    v = field.values
    assert v["sim.dt"] == 0.1
    # every value either comes from field.md, from the calibration (docs/results/calibration), or is a guess
    assert all(src.startswith(("field.md", "fit: lanenav calibrate", "guess", "superseded", "default"))
               for src in field.sources.values()), field.sources
    assert (v["robot.max_linear_accel_mps2"], v["robot.max_linear_decel_mps2"],
            v["robot.max_angular_accel_radps2"]) == (2.2, 1.5, 4.0)
    assert 0.15 <= v["timing.perception_latency_s"] <= 0.45
    assert field.ranges["timing.perception_latency_s"] == (0.15, 0.45)


def _write(tmp_path, text, name="bot.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("text,needles", [
    ("[robot]\ntread = 0.5\n", ["bot.toml", "tread", "did you mean", "tread_m"]),
    ("[robots]\n", ["bot.toml", "robots", "robot"]),
    ("[robot]\ntread_m = 7.0\n", ["bot.toml", "tread_m", "7.0"]),
    ('[robot]\ntread_m = { value = 0.5, unit = "cm" }\n', ["bot.toml", "tread_m", "cm", "'m'"]),
    ("[timing]\nperception_latency_s = { value = 0.5, range = [0.1, 0.4] }\n",
     ["bot.toml", "perception_latency_s", "0.5", "outside its own range"]),
    ("[timing]\nperception_latency_s = { value = 0.2, range = [0.4, 0.1] }\n", ["bot.toml", "lo <= hi"]),
    ("[timing]\nperception_latency_s = { value = 0.2, range = [0.1, 99.0] }\n", ["bot.toml", "99"]),
    ('[robot]\ntread_m = { value = 0.5, sauce = "x" }\n', ["bot.toml", "sauce"]),
    ("[robot\n", ["bot.toml", "TOML"]),
])
def test_toml_errors_are_clear(tmp_path, text, needles):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        profiles.load(path)
    for n in needles:
        assert n in str(exc.value)


def test_unknown_profile_name():
    with pytest.raises(ConfigError, match="did you mean field"):
        profiles.load("fild")
    with pytest.raises(ConfigError, match="does not exist"):
        SimConfig(profile="/nonexistent/robot.toml")


def test_user_profile_round_trip(tmp_path):
    path = _write(tmp_path, 'name = "mine"\n[sim]\ndt = 0.05\n[robot]\ntread_m = 0.52\n'
                            '[timing]\nperception_latency_s = { value = 0.2, unit = "s", source = "bench", '
                            'range = [0.1, 0.3] }\n')
    p = profiles.load(path)
    assert p.name == "mine" and p.values["robot.tread_m"] == 0.52 and p.ranges == {
        "timing.perception_latency_s": (0.1, 0.3)}
    assert p.sources["timing.perception_latency_s"] == "bench"
    out = p.to_toml(tmp_path / "copy.toml")
    q = profiles.load(out)
    assert (q.values, q.ranges, q.sources) == (p.values, p.ranges, p.sources)
    w = p.with_values({"robot.yaw_time_constant_s": 0.4})
    assert w.values["robot.yaw_time_constant_s"] == 0.4 and p.values["robot.yaw_time_constant_s"] == 0.0
    assert w.overrides()["robot"]["yaw_time_constant_s"] == 0.4
    with pytest.raises(ConfigError, match="outside its own range"):
        p.with_values({"timing.perception_latency_s": 0.35})
    cfg = SimConfig(profile=path)
    assert cfg.dt == 0.05 and cfg.robot.tread_m == 0.52 and cfg.timing.perception_latency_s == 0.2
    assert SimConfig.from_dict(cfg.to_dict()) == cfg


def test_simconfig_profile_is_the_base_layer():
    cfg = SimConfig(profile="field", target_speed=2.0)
    field = profiles.load("field").overrides()
    assert cfg.robot == DiffDriveParams(**field["robot"]) and cfg.timing == TimingParams(**field["timing"])
    assert cfg.sensors == SensorParams(**field["sensors"]) and cfg.dt == 0.1
    merged = SimConfig(profile="field", robot={"tread_m": 0.5}, dt=0.05)
    assert merged.robot.tread_m == 0.5 and merged.robot.yaw_time_constant_s == FIELD_TAU and merged.dt == 0.05
    given = SimConfig(profile="field", robot=DiffDriveParams(tread_m=0.5))
    assert given.robot == DiffDriveParams(tread_m=0.5)       # an object is used as is
    with pytest.raises(ConfigError, match="did you mean tread_m"):
        SimConfig(profile="field", robot={"tread": 0.5})
    for c in (cfg, merged, given, SimConfig(profile="ideal")):
        d = c.to_dict()
        assert SimConfig.from_dict(d) == c
        assert SimConfig.from_dict(json.loads(json.dumps(d))) == c
    assert cfg.to_dict()["profile"] == "field"
    assert cfg.profile_values()["robot.yaw_time_constant_s"] == FIELD_TAU


def test_make_config_merges_nested_sections():
    base = SimConfig(profile="ideal", robot=DiffDriveParams(tread_m=0.5))
    cfg = make_config(base, robot={"latency_steps": 2})
    assert cfg.robot.tread_m == 0.5 and cfg.robot.latency_steps == 2
    cfg = make_config({"profile": "ideal", "robot": {"tread_m": 0.5}}, robot={"latency_steps": 2})
    assert cfg.robot.tread_m == 0.5 and cfg.robot.latency_steps == 2
    cfg = make_config(base, reward={"lateral": 2.0})
    assert cfg.reward.lateral == 2.0 and cfg.reward.progress == base.reward.progress
    with pytest.raises(ConfigError, match="latency_step"):
        make_config(base, robot={"latency_step": 2})
    # a new profile keeps what the config changed and takes the rest from the new profile
    cfg = make_config(base, profile="field")
    assert cfg.robot.tread_m == 0.5 and cfg.robot.yaw_time_constant_s == FIELD_TAU and cfg.dt == 0.1


def test_gym_make_and_make_vec_take_a_profile():
    env = gym.make("LaneNav-v0", profile="field", target_speed=2.0, disable_env_checker=True)
    assert env.unwrapped.cfg.robot.yaw_time_constant_s == FIELD_TAU and env.unwrapped.cfg.dt == 0.1
    venv = gym.make_vec("LaneNav-v0", num_envs=2, vectorization_mode="vector_entry_point", profile="field")
    assert venv.unwrapped.cfg.timing.perception_latency_s == profiles.load("field").values["timing.perception_latency_s"]
    env = gym.make("LaneNav-v0", profile="ideal", disable_env_checker=True)
    assert env.unwrapped.cfg.dt == 0.02


def test_cli_profile(tmp_path, capsys):
    js = tmp_path / "out.json"
    assert main(["evaluate", "--profile", "field", "--speed", "1.5", "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    assert data["profile"]["name"] == "field" and data["config"]["profile"] == "field"
    assert data["profile"]["values"]["robot.yaw_time_constant_s"] == FIELD_TAU
    assert data["config"]["dt"] == 0.1
    capsys.readouterr()
    assert main(["evaluate", "--profile", "fild"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lanenav: error:") and "fild" in err and "Traceback" not in err


def test_default_profile_is_field():
    cfg = SimConfig()
    assert profiles.DEFAULT == "field" and cfg.profile == "field"
    assert cfg.robot.yaw_time_constant_s == FIELD_TAU and cfg.dt == 0.1
