"""The lanenav CLI: evaluate writes the documented JSON; bad arguments exit 2 with one clear line."""

import csv
import json

import pytest

from lanenav_gym.cli import main
from lanenav_gym.metrics import METRIC_KEYS


def test_evaluate_writes_json_trace_and_figures(tmp_path):
    out = tmp_path / "x"
    js = tmp_path / "out.json"
    rc = main(["evaluate", "--track", "ai-formula", "--mode", "preset", "--controller", "thesis",
               "--speed", "2.0", "--json", str(js), "--out", str(out)])
    assert rc == 0
    data = json.loads(js.read_text())
    assert set(METRIC_KEYS) <= set(data["metrics"])
    assert set(data["metrics"]["lines_seen_fraction"]) == {"2", "1", "0"}
    assert data["metrics"]["lap_completed"] is True
    assert data["config"]["target_speed"] == 2.0 and data["config"]["controller"] == "thesis"
    for f in ("trace.csv", "trajectory.png", "timeseries.png", "metrics.json"):
        assert (out / f).stat().st_size > 0
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    assert {"t", "x", "y", "phi", "v", "omega"} <= set(header)


@pytest.mark.parametrize("argv,needle", [
    (["evaluate", "--track", "atlantis"], "atlantis"),
    (["evaluate", "--controller", "telepathy"], "telepathy"),
    (["evaluate", "--track", "/nonexistent/track.csv"], "track.csv"),
    (["evaluate", "--laps", "0"], "laps"),
    (["evaluate", "--set", "start_offset_m=-1"], "start_offset_m"),
    (["evaluate", "--schedule", "/nonexistent/schedule.json"], "schedule"),
])
def test_bad_arguments_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("lanenav: error:") and needle in err
    assert "Traceback" not in err


def test_negative_speed_is_rejected_by_argparse(capsys):
    assert main(["evaluate", "--speed", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lanenav: error:") and "--speed" in err and "-1" in err
    assert len(err.strip().splitlines()) == 1


def test_reproduce_small(tmp_path):
    rc = main(["reproduce", "--mode", "preset", "--controllers", "thesis", "huang2009", "--speeds", "2.0",
               "--out", str(tmp_path)])
    assert rc == 0
    table = (tmp_path / "table.md").read_text()
    assert "| 2.0 | thesis | yes |" in table and "(136.60)" in table
    assert (tmp_path / "trajectory_v2.0.png").exists() and (tmp_path / "results.csv").exists()


def test_list_names_what_every_option_accepts(capsys):
    """`lanenav list` prints the built-in names; each of them loads (held-out runs start from this list)."""
    from lanenav_gym import profiles, tracks
    from lanenav_gym.world.scenario import BUILTINS

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in tracks.names() + profiles.names() + list(BUILTINS) + ["thesis", "mpc", "ppo:PATH", "random:<seed>"]:
        assert f" {name} " in f" {out} ".replace("\n", " "), name
    assert main(["list", "profiles"]) == 0
    out = capsys.readouterr().out
    assert "field" in out and "suzuka" not in out


def test_list_unknown_kind_exits_2(capsys):
    assert main(["list", "trakcs"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lanenav: error:") and "did you mean tracks" in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_compare_records_the_profile(tmp_path):
    """Every results-producing command names its profile in a JSON file (compare: config.json)."""
    out = tmp_path / "cmp"
    rc = main(["compare", "--controllers", "thesis", "--speeds", "2.0", "--profile", "ideal",
               "--set", "max_time_s=2", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "config.json").read_text())
    assert data["profile"]["name"] == "ideal" and data["controllers"] == ["thesis"]
    assert data["profile"]["values"]["sim.dt"] == 0.02


def test_obstacle_options_are_seen_by_the_set_values(tmp_path, capsys):
    """--obstacles and --set obstacle_sensor=... build one SimConfig: the sensor check sees the objects."""
    rc = main(["evaluate", "--obstacles", "signal", "--set", "obstacle_sensor=detect", "--set", "max_time_s=1"])
    err = capsys.readouterr().err
    assert rc == 2 and "obstacle_sensor='detect' needs mode='vision'" in err and "obstacles=None" not in err
    js = tmp_path / "o.json"
    assert main(["evaluate", "--obstacles", "cones", "--set", "max_time_s=1", "--json", str(js)]) == 0
    assert json.loads(js.read_text())["config"]["v_min"] == 0.0


@pytest.mark.slow
def test_compare_runs_an_image_policy_in_vision_mode(tmp_path):
    """issue 11's `lanenav compare --controllers thesis ... ppo-pixels` without --mode: the pixel policy's laps
    run in vision mode (it needs the camera), the others in preset mode, and results.md says so."""
    out = tmp_path / "cmp"
    rc = main(["compare", "--controllers", "thesis", "ppo-pixels", "--speeds", "1.5", "--workers", "1",
               "--set", "max_time_s=1", "--out", str(out)])
    assert rc == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {r["controller"]: r["mode"] for r in rows} == {"thesis": "preset", "ppo-pixels": "vision"}
    assert "`ppo-pixels` vision" in (out / "results.md").read_text()
