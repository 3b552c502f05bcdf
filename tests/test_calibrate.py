"""`lanenav calibrate`: a real (tiny) CMA-ES calibration over the batched core, resume after kill -9,
the fitted profile file, and clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from killpoint import kill_at_eval
from lanenav_gym import profiles
from lanenav_gym.cli import main
from lanenav_gym.errors import ConfigError
from tuning.calibrate import CAL_METRICS, CalibrateConfig, ParamSpace, calibrate, row_loss
from tuning.journal import read_journal

TINY = dict(budget=8, popsize=4, lap_fraction=0.08, seeds=1,
            params=("robot.yaw_time_constant_s", "robot.speed_gain", "timing.perception_latency_s"))


def test_cli_run_writes_a_loadable_fitted_profile_and_the_table(tmp_path, capsys):
    out = tmp_path / "cal"
    rc = main(["calibrate", "--out", str(out), "--budget", "4", "--popsize", "4", "--lap-fraction", "0.08",
               "--params", "robot.speed_gain", "timing.perception_latency_s", "--no-progress"])
    assert rc == 0
    for name in ("profile.toml", "table.md", "table.csv", "calibration.json", "fit.png", "fit.pdf",
                 "convergence.png", "evals.jsonl", "state.pkl"):
        assert (out / name).is_file(), name
    fitted = profiles.load(out / "profile.toml")
    res = json.loads((out / "calibration.json").read_text())
    vals = res["fitted_values"]
    assert set(vals) == {"robot.speed_gain", "timing.perception_latency_s"}
    base = profiles.load("field")
    for k, v in vals.items():
        lo, hi = base.ranges[k]
        assert lo <= v <= hi
        assert fitted.values[k] == pytest.approx(v, rel=1e-12)
        assert fitted.sources[k].startswith("fit: lanenav calibrate")
    # every other value is the base profile's
    for k, v in base.values.items():
        if k not in vals:
            assert fitted.values[k] == v
    kinds = {(r["speed"], r["kind"]) for r in res["table"]}
    assert kinds == {(1.5, "fitted"), (2.0, "predicted")}
    assert {r["metric"] for r in res["table"]} == set(CAL_METRICS)
    text = capsys.readouterr().out
    assert "predicted" in text and "fitted" in text
    evals = [r for r in read_journal(out / "evals.jsonl") if r["type"] == "eval"]
    assert len(evals) == 4 and all(np.isfinite(r["loss"]) for r in evals)


RUN = """
from tuning.calibrate import CalibrateConfig, calibrate

calibrate(CalibrateConfig(**eval(sys.argv[3])), out)
"""


def test_kill_minus_9_then_resume_equals_straight_run(tmp_path):
    straight = calibrate(CalibrateConfig(**TINY), tmp_path / "straight")
    killed = tmp_path / "killed"
    kill_at_eval(RUN, killed, 6, repr(TINY))
    assert not (killed / "profile.toml").exists()
    with (killed / "evals.jsonl").open("ab") as fh:   # a half-written last line, too
        fh.write(b'{"type":"eval","gen')
    resumed = calibrate(CalibrateConfig(**TINY), killed, resume=True)
    assert resumed.values == straight.values
    assert resumed.table == straight.table
    assert any(r["type"] == "resume" for r in read_journal(killed / "evals.jsonl"))


def test_loss_is_zero_on_the_thesis_values_and_grows_with_the_ratio():
    cfg = CalibrateConfig()
    ref = {m: 1.0 + i for i, m in enumerate(CAL_METRICS)}
    ours = dict(ref, lap_completed=1.0)
    assert row_loss(ours, ref, cfg)[0] == 0.0
    worse = dict(ours, mae_lateral_m=ref["mae_lateral_m"] * 2)
    worst = dict(ours, mae_lateral_m=ref["mae_lateral_m"] * 4)
    assert 0 < row_loss(worse, ref, cfg)[0] < row_loss(worst, ref, cfg)[0]
    # over- and under-estimates by the same factor cost the same
    under = dict(ours, mae_lateral_m=ref["mae_lateral_m"] / 2)
    assert row_loss(under, ref, cfg)[0] == pytest.approx(row_loss(worse, ref, cfg)[0])
    # an incomplete lap costs the penalty
    assert row_loss(dict(ours, lap_completed=0.0), ref, cfg)[0] >= cfg.incomplete_penalty


@pytest.mark.parametrize("kwargs, match", [
    (dict(params=tuple(f"p{i}" for i in range(9))), "at most 8"),
    (dict(modes=("lidar",)), "modes"),
    (dict(weights={"lap_time": 1.0}), "unknown calibration metric"),
    (dict(weights={"mae_lateral_m": -1.0}), "finite number >= 0"),
    (dict(budget=0), "budget"),
    (dict(lap_fraction=0.0), "lap_fraction"),
    (dict(fit_speeds=(1.7,)), "no table row"),
])
def test_bad_configs_are_clear_errors(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        CalibrateConfig(**kwargs)


def test_parameter_without_a_range_is_refused():
    with pytest.raises(ConfigError, match="has no range"):
        ParamSpace.from_profile(profiles.load("field"), ["robot.tread_m"])


@pytest.mark.parametrize("argv, match", [
    (["--params", "robot.tread_m"], "has no range"),
    (["--params", "sensors.camera_yaw_offset_rad"], "at least 2 parameters"),
    (["--lap-fraction", "2"], "lap-fraction"),
    (["--weight", "mae_lateral_m"], "METRIC=W"),
])
def test_cli_errors_are_one_line_and_write_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "cal"
    rc = main(["calibrate", "--out", str(out), "--no-progress", *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("lanenav: error:") and match in err and "Traceback" not in err
    assert not out.exists()


def test_cli_refuses_a_non_empty_out_dir(tmp_path, capsys):
    out = tmp_path / "cal"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["calibrate", "--out", str(out), "--no-progress"]) == 2
    assert "not an empty directory" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"
