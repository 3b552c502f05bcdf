"""User controllers (issue 10 part 1): examples/my_controllers.py tuned through `lanenav tune` serially, on
a process pool and on a real dask LocalCluster, with identical schedules; one registry for every path;
entry points; unknown-name errors that list the plugin controllers."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import agents
from agents import plugins
from lanenav_gym.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "my_controllers.py"

TOML = """
[tune]
speeds = [1.5, 2.5]
budget = 24
popsize = 4
top_k = 1

[tune.final]
lap_fraction = 0.03
seeds = 1

[scenarios]
lap_fraction = 0.02
seeds = 1
"""


@pytest.fixture
def registry():
    """Restore the process-wide registry after the test (other tests see the built-ins only)."""
    saved = (dict(agents._REGISTRY), dict(agents._CONTROLLERS), dict(plugins._LOADED), dict(plugins.ORIGIN),
             plugins._ENTRY_POINTS_DONE, list(sys.path), set(sys.modules))
    yield
    reg, ctl, loaded, origin, ep_done, path, mods = saved
    for d, old in ((agents._REGISTRY, reg), (agents._CONTROLLERS, ctl), (plugins._LOADED, loaded),
                   (plugins.ORIGIN, origin)):
        d.clear()
        d.update(old)
    plugins._ENTRY_POINTS_DONE = ep_done
    sys.path[:] = path
    for m in set(sys.modules) - mods:
        if m.startswith(("my_controllers", "lanenav_ep_demo", "gone_controllers")):
            del sys.modules[m]


def _err(capsys, argv) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("lanenav: error: ") and "Traceback" not in err and err.count("\n") == 1
    return err


def test_unknown_controller_lists_plugins_and_never_suggests_the_typed_name(capsys, registry, tmp_path):
    err = _err(capsys, ["tune", "--controller", "pd-lat", "--out", str(tmp_path / "r")])
    assert "unknown controller 'pd-lat'" in err and "Did you mean" not in err
    assert "No plugin controllers are registered" in err and "--plugin MODULE" in err
    err = _err(capsys, ["tune", "--plugin", str(EXAMPLE), "--controller", "pd-lt",
                        "--out", str(tmp_path / "r")])
    assert "Did you mean 'pd-lat'" in err and "'pd-lt'," not in err and "'pd-lt'?" not in err
    assert "Registered by plugins: pd-lat (my_controllers)" in err
    # a factory that is not a Policy class is an agent: tuning it says so, it does not offer its own name
    agents.register("pd-fn", lambda **kw: agents.make("stanley", **kw))
    with pytest.raises(ValueError, match="is an agent, not a controller") as exc:
        agents.tunable("pd-fn")
    assert "Did you mean" not in str(exc.value)
    err = _err(capsys, ["evaluate", "--plugin", "no_such_module_xyz", "--controller", "pd-lat"])
    assert "plugin module 'no_such_module_xyz' not found" in err


def test_one_registry_for_make_tunable_and_the_tuning_api(registry):
    from tuning.space import GainSpace

    agents.load_plugins([str(EXAMPLE)])
    cls = agents.get_class("pd-lat")
    assert cls.__module__ == "my_controllers"
    assert "pd-lat" in agents.names() and "pd-lat" in agents.controller_names()
    assert agents.tunable("PD_Lat") == cls.TUNABLE
    space = GainSpace.from_controller("pd-lat")
    assert space.names == ("k_p", "k_d", "ff")
    pol = space.make_policy(np.full((3, 3), 0.5))
    assert type(pol) is cls and pol.gains.batch_size == 3
    obs = np.array([2.0, 0.1, 2.5, 0.1, 3.0, 0.1, 1.5, 0.0, 1.5, 1.0, 1.0])
    act = agents.make("pd-lat", k_p=1.0).act(obs)
    assert act.shape == (2,) and act[1] > 0  # the lane is to the left (e_y < 0): turn left
    with pytest.raises(ValueError, match="built-in"):
        agents.register("stanley", cls)
    with pytest.raises(ValueError, match="PDLatPolicy.name is 'pd-lat'; set name = 'pd-other'"):
        agents.register("pd-other", cls)


def test_entry_point_group_registers_a_controller(registry, tmp_path):
    (tmp_path / "lanenav_ep_demo.py").write_text(EXAMPLE.read_text().replace(
        'agents.register("pd-lat", PDLatPolicy, overwrite=True)', ""))
    dist = tmp_path / "lanenav_ep_demo-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: lanenav-ep-demo\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[lanenav.controllers]\npd-lat = lanenav_ep_demo:PDLatPolicy\n")
    sys.path.insert(0, str(tmp_path))
    plugins._ENTRY_POINTS_DONE = False
    agents.load_plugins()
    assert agents.get_class("pd-lat").__module__ == "lanenav_ep_demo"
    assert plugins.ORIGIN["pd-lat"].startswith("entry point pd-lat")
    assert plugins.source("pd-lat")["plugin"].startswith("entry point pd-lat")


def _tune(tmp_path: Path, name: str, *extra: str) -> dict:
    out = tmp_path / name
    assert main(["tune", "--plugin", str(EXAMPLE), "--controller", "pd-lat",
                 "--config", str(tmp_path / "t.toml"),
                 "--seed", "4", "--out", str(out), "--no-progress", "--no-report", *extra]) == 0
    sched = json.loads((out / "schedule.json").read_text())
    return sched


def test_plugin_controller_tuned_serially_and_on_two_workers(registry, tmp_path, capsys):
    (tmp_path / "t.toml").write_text(TOML)
    serial = _tune(tmp_path, "serial")
    pooled = _tune(tmp_path, "pool", "--workers", "2")
    assert serial == pooled
    assert sorted(serial["speeds"]) == [1.5, 2.5] and all(np.isfinite(c) for c in serial["meta"]["costs"])
    assert serial["meta"]["plugin"] == str(EXAMPLE)
    assert serial["meta"]["controller_module"] == "my_controllers"
    assert "pd-lat" in json.dumps(serial) and "k_p" in json.dumps(serial)


def test_plugin_controller_tuned_on_a_dask_local_cluster(registry, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    (tmp_path / "t.toml").write_text(TOML)
    serial = _tune(tmp_path, "serial")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = _tune(tmp_path, "dask", "--scheduler", cluster.scheduler_address)
        # a plugin the workers cannot import: one clear error when connecting, not a failure per task
        gone = tmp_path / "gone_controllers.py"
        gone.write_text("X = 1\n")
        agents.load_plugins([str(gone)])
        gone.unlink()
        from lanenav_gym.errors import UsageError
        from tuning.parallel import Evaluator

        with pytest.raises(UsageError, match="could not load the controller plugins.*gone_controllers.py"):
            Evaluator(scheduler=cluster.scheduler_address)
    assert serial == remote


def test_plugin_controller_in_evaluate_and_compare_on_two_workers(registry, tmp_path, capsys):
    """`compare` runs its laps in a process pool: the workers build pd-lat (and pd-lat@schedule) too."""
    (tmp_path / "t.toml").write_text(TOML)
    _tune(tmp_path, "pd")
    sched = tmp_path / "pd" / "schedule.json"
    out = tmp_path / "cmp"
    assert main(["compare", "--plugin", str(EXAMPLE), "--controllers", "stanley", "pd-lat", f"pd-lat@{sched}",
                 "--speeds", "1.5", "--set", "max_time_s=3", "--workers", "2", "--out", str(out)]) == 0
    text = (out / "results.csv").read_text()
    assert text.count("pd-lat") >= 2 and f"pd-lat@{sched}" in text
    assert main(["evaluate", "--plugin", str(EXAMPLE), "--controller", f"pd-lat@{sched}", "--speed", "1.5",
                 "--set", "max_time_s=2", "--json", str(tmp_path / "ev.json")]) == 0
    assert json.loads((tmp_path / "ev.json").read_text())
