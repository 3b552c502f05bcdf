"""`lanenav tune`: clear errors (exit 2, one line), a tiny end-to-end run with a TOML file, resume, report."""

from __future__ import annotations

import json

import pytest

from lanenav_gym.cli import main

TOML = """
[tune]
speeds = [1.5, 2.0]
budget = 48
popsize = 4
top_k = 2

[tune.final]
lap_fraction = 0.05
seeds = 1

[scenarios]
lap_fraction = 0.02
seeds = 2

[[scenarios.perturbations]]
name = "offset"
start_offset_m = 0.2

[objective]
lateral = 1.5
"""


def _err(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("lanenav: error: ") and "Traceback" not in err
    return err


@pytest.mark.parametrize("argv, msg", [
    (["--controller", "thesys"], "unknown controller"),
    (["--speeds"], "speed list is empty"),
    (["--bound", "lambda_a=3,0.1"], "inverted"),
    (["--bound", "k1=0.1,1"], "does not tune"),
    (["--method", "sgd"], "unknown method"),
    (["--budget", "10"], "too small"),
    (["--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "1"], "cannot reach the dask scheduler"),
])
def test_clear_errors(capsys, tmp_path, argv, msg):
    if "--scheduler" in argv:
        pytest.importorskip("distributed")
    err = _err(capsys, ["tune", "--out", str(tmp_path / "r"), "--no-progress", "--no-report", *argv])
    assert msg in err


def test_resume_errors(capsys, tmp_path):
    assert "nothing to resume" in _err(capsys, ["tune", "--resume", str(tmp_path / "none"), "--no-progress"])
    assert "--out DIR is required" in _err(capsys, ["tune", "--no-progress"])


def test_tiny_run_with_toml_then_resume_and_report(capsys, tmp_path):
    cfg = tmp_path / "t.toml"
    cfg.write_text(TOML)
    out = tmp_path / "run"
    assert main(["tune", "--config", str(cfg), "--out", str(out), "--seed", "3", "--no-progress",
                 "--no-report"]) == 0
    conf = json.loads((out / "config.json").read_text())
    assert conf["seed"] == 3 and conf["weights"]["lateral"] == 1.5 and conf["scenarios"]["lap_fraction"] == 0.02
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["controller"] == "thesis" and sched["speeds"] == [1.5, 2.0]
    # the schedule loads into the controller and interpolates between the tuned speeds
    import agents

    pol = agents.make("thesis", schedule=str(out / "schedule.json"))
    g = pol.gains_for([1.75])
    mid = 0.5 * (sched["gains"]["lambda_a"][0] + sched["gains"]["lambda_a"][1])
    assert float(g.lambda_a[0]) == pytest.approx(mid)
    assert "drop --seed" in _err(capsys, ["tune", "--resume", str(out), "--seed", "4", "--no-progress"])
    assert main(["tune", "--resume", str(out), "--no-progress", "--no-report"]) == 0
    assert json.loads((out / "schedule.json").read_text()) == sched
    capsys.readouterr()
    assert main(["tune-report", str(out), "--unseen", "--extra-speeds", "--tuned-max-m", "20",
                 "--no-progress"]) == 0
    md = (out / "report.md").read_text()
    assert "| ai-formula | 1.75 | between |" in md and "MAE lat thesis defaults" in md
    val = json.loads((out / "validation.json").read_text())
    assert val[0]["controller"] == "thesis" and "mae_lateral_m" in val[0]["defaults"]
    for png in ("convergence.png", "gains_vs_speed.png", "laps.png"):
        assert (out / png).stat().st_size > 1000
