"""Paper figures and comparison statistics: units on both axes of every figure the project writes, PDF
beside PNG, --style, the t-interval / paired-test logic on synthetic numbers, readable compare labels."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.figure  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from lanenav_gym.plots import has_unit  # noqa: E402


class _Saved(list):
    """(path, axis labels) of every saved figure; ``figures``: path -> the Figure."""

    def __init__(self) -> None:
        super().__init__()
        self.figures: dict = {}


@pytest.fixture
def saved_axes(monkeypatch):
    """Every figure saved while the test runs: (path, [(xlabel, ylabel) of each Axes])."""
    seen = _Saved()
    figures = seen.figures
    real = matplotlib.figure.Figure.savefig

    def spy(self, fname, *a, **kw):
        labels = []
        for ax in self.axes:
            if not ax.get_visible() or not (ax.lines or ax.patches or ax.collections):
                continue
            # a shared axis (timeseries panels) is labelled once, on the panel that shows its ticks
            xs = [sib.get_xlabel() for sib in ax.get_shared_x_axes().get_siblings(ax)]
            ys = [sib.get_ylabel() for sib in ax.get_shared_y_axes().get_siblings(ax)]
            labels.append((next((x for x in xs if x), ""), next((y for y in ys if y), "")))
        seen.append((str(fname), labels))
        figures[str(fname)] = self
        return real(self, fname, *a, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    return seen


def saved_axes_figures(seen, name: str):
    """The saved figure whose file name ends with ``name``."""
    figs = seen.figures
    return next(f for p, f in figs.items() if p.endswith(name))


def _assert_units(seen, expect_min: int) -> None:
    assert len(seen) >= expect_min
    for path, labels in seen:
        assert labels, f"{path}: no axes with data"
        for x, y in labels:
            assert has_unit(x) and has_unit(y), f"{path}: axis labels without units: x={x!r}, y={y!r}"


def test_has_unit_pattern():
    assert has_unit("x [m]") and has_unit("loss [-] (log)") and has_unit("v_t [m/s]")
    assert not has_unit("mae_lateral_m") and not has_unit("") and not has_unit("objective []")


# ------------------------------------------------------------------------------------------- statistics
def test_mean_interval_on_known_numbers():
    from lanenav_gym.stats import mean_interval

    iv = mean_interval([1.0, 2.0, 3.0])
    # s = 1, t_{0.975, 2} = 4.302652729911275 (tables): half-width 4.3027 / sqrt(3)
    assert iv.n == 3 and iv.mean == pytest.approx(2.0)
    assert iv.half_width == pytest.approx(4.302652729911275 / math.sqrt(3), rel=1e-9)
    assert iv.lo == pytest.approx(2.0 - iv.half_width) and iv.hi == pytest.approx(2.0 + iv.half_width)
    one = mean_interval([5.0, None, float("nan")])  # missing values are dropped: n=1, no interval
    assert (one.mean, one.lo, one.hi, one.n, one.half_width) == (5.0, None, None, 1, None)
    assert mean_interval([]).mean is None
    wide = mean_interval([1.0, 2.0, 3.0], level=0.99)
    assert wide.half_width > iv.half_width


def test_paired_test_on_synthetic_numbers():
    from lanenav_gym.stats import paired_test

    a = [1.0, 2.0, 3.0, 4.0]
    # differences 0.1 0.3 0.2 0.4: mean 0.25, s = 0.1291, t = 3.873 with 3 dof -> p = 0.0305 (tables)
    res = paired_test(a, [1.1, 2.3, 3.2, 4.4])
    assert res.n == 4 and res.mean_diff == pytest.approx(0.25)
    assert 0.029 < res.p_value < 0.032 and res.significant is True
    # the same differences in a different order of the pairs give the same test
    assert paired_test(a[::-1], [4.4, 3.2, 2.3, 1.1]).p_value == pytest.approx(res.p_value)
    # differences that cancel: not significant; unpaired analysis would be the same, pairing matters below
    assert paired_test(a, [1.1, 1.9, 3.2, 3.8]).significant is False
    # a small but consistent shift against a large spread between settings: significant only when paired
    big = [1.0, 10.0, 100.0, 50.0, 5.0]
    shifted = [x + 0.01 + 0.001 * i for i, x in enumerate(big)]
    assert paired_test(big, shifted).significant is True
    # identical: p = 1; constant nonzero shift: p = 0
    assert paired_test(a, a).p_value == 1.0 and paired_test(a, a).significant is False
    assert paired_test(a, [x + 1.0 for x in a]).significant is True
    # pairs with a missing value are dropped; one pair left: no test
    res1 = paired_test([1.0, None, 3.0], [2.0, 5.0, None])
    assert res1.n == 1 and res1.p_value is None and res1.significant is None
    from lanenav_gym.errors import ConfigError

    with pytest.raises(ConfigError, match="equally long"):
        paired_test([1.0], [1.0, 2.0])


def _rows(seeds: int = 4) -> list[dict]:
    """Synthetic compare rows: b is clearly worse than a on every seed, c equals a up to noise that cancels."""
    rows = []
    noise = [0.002, -0.002, 0.001, -0.001, 0.0][:seeds]
    for track in ("t1", "t2"):
        for s in range(seeds):
            base = 0.05 + 0.01 * s + (0.02 if track == "t2" else 0.0)
            for c, mae in (("a", base), ("b@runs/st1/schedule.json", base + 0.03), ("c", base + noise[s])):
                rows.append({"controller": c, "speed": 1.5, "track": track, "seed": s, "lap_completed": True,
                             "mae_lateral_m": mae, "max_abs_lateral_m": 3 * mae, "completion_time_s": 30.0 + s})
    return rows


def test_markdown_marks_not_significant_differences():
    from agents.rl_cli import markdown_tables, stats_rows

    rows = _rows()
    ctrls = ["a", "b@runs/st1/schedule.json", "c"]
    md = markdown_tables(rows, ctrls, [1.5], ["t1", "t2"])
    assert "95 % Student-t interval over 4 seeds" in md
    lines = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| ") and "---" not in ln}
    assert "b@st1" in lines and "runs/" not in md  # readable label, no path
    t1 = md.split("## t1")[1].split("## t2")[0]
    row_b = next(ln for ln in t1.splitlines() if ln.startswith("| b@st1"))
    row_c = next(ln for ln in t1.splitlines() if ln.startswith("| c "))
    cells_b, cells_c = row_b.split("|")[2:-1], row_c.split("|")[2:-1]
    mae_col = [h for h, _ in __import__("agents.rl_cli", fromlist=["x"]).TABLE_COLUMNS].index("MAE lat m")
    assert "±" in cells_b[mae_col] and "(n.s.)" not in cells_b[mae_col]
    assert "(n.s.)" in cells_c[mae_col]
    pooled = md.split("paired over seeds and tracks")[1]
    assert "n=8" in pooled  # 4 seeds x 2 tracks matched pairs
    st = [r for r in stats_rows(rows, ctrls, [1.5], ["t1", "t2"])
          if r["metric"] == "mae_lateral_m" and r["track"] == "t1"]
    assert [r["label"] for r in st] == ["a", "b@st1", "c"]
    assert st[0]["p_vs_first"] is None and st[1]["significant"] is True and st[2]["significant"] is False
    assert st[1]["mean"] == pytest.approx(0.05 + 0.015 + 0.03) and st[1]["n"] == 4
    assert "every seed gave the same lap" not in md
    same = [dict(r, mae_lateral_m=0.1) for r in rows]
    assert "every seed gave the same lap" in markdown_tables(same, ctrls, [1.5], ["t1", "t2"])
    one = markdown_tables(_rows(1), ctrls, [1.5], ["t1"])
    assert "n=1 (one seed)" in one and "±" not in one.split("## t1")[1].split("## v_t")[0]


def test_entry_labels_are_readable_and_unique():
    from agents.rl_cli import entry_label, entry_labels

    assert entry_label("thesis") == "thesis"
    assert entry_label("stanley@runs/st1/schedule.json") == "stanley@st1"
    assert entry_label("stanley@gains_fast.json") == "stanley@gains_fast"
    assert entry_label("ppo:runs/ppo1/best_model.zip") == "ppo (ppo1/best_model)"
    labels = entry_labels(["stanley@a/st/schedule.json", "stanley@b/st/schedule.json", "thesis"])
    assert len(set(labels.values())) == 3 and labels["thesis"] == "thesis"


# ------------------------------------------------------------------------------------------- figures
def test_compare_outputs_have_units_pdf_and_stable_order(saved_axes, tmp_path):
    from agents.rl_cli import write_outputs
    from lanenav_gym.plots import CONTROLLER_COLOURS

    rows = []
    for s in range(3):
        for c, off in (("stanley", 0.0), ("thesis", 0.05)):
            p = np.linspace(0.0, 20.0, 50)
            rows.append({"controller": c, "speed": 1.5, "track": "ai-formula", "seed": s, "lap_completed": False,
                         "mae_lateral_m": 0.1 + off + 0.01 * s, "mae_heading_rad": 0.02, "speed_std_mps": 0.1,
                         "completion_time_s": None,
                         "_trace": {"x": p.tolist(), "y": (0.1 * p).tolist(), "progress": p.tolist(),
                                    "e_y": (off + 0.01 * s * np.sin(p)).tolist()}})
    out = tmp_path / "cmp"
    write_outputs(rows, out, ["stanley", "thesis"], [1.5], ["ai-formula"])
    _assert_units(saved_axes, 4)
    for stem in ("traj_ai-formula_1.5", "lateral_ai-formula_1.5", "bar_mae_lateral_m_ai-formula"):
        assert (out / f"{stem}.png").is_file() and (out / f"{stem}.pdf").is_file()
    assert not list(out.glob("bar_completion_time_s*"))  # no lap time, no figure
    # the lateral figure: both controllers on one axis, their own colours, in --controllers order, with bands
    import matplotlib.pyplot as plt
    from lanenav_gym.plots import lateral_figure

    saved_axes.clear()
    curves = {"stanley": [r["_trace"] for r in rows if r["controller"] == "stanley"],
              "thesis": [r["_trace"] for r in rows if r["controller"] == "thesis"]}
    fig_before = set(plt.get_fignums())
    lateral_figure(curves, tmp_path / "lat.png")
    assert set(plt.get_fignums()) == fig_before  # closed after saving
    assert [p.rsplit(".", 1)[1] for p, _ in saved_axes] == ["png", "pdf"]
    labels = saved_axes[0][1]
    assert labels == [("distance along the reference [m]", "lateral error e_y [m] (left +)")]
    from lanenav_gym.plots import controller_colour

    assert controller_colour("stanley (mean of 3 seeds)") == CONTROLLER_COLOURS["stanley"]


def test_report_and_calibration_figures_have_units(saved_axes, tmp_path):
    from lanenav_gym.plots import timeseries_figure, trajectory_figure
    from lanenav_gym.tracks import load
    from tuning.calibrate import plot_calibration
    from tuning.report import Comparison, _figures
    from tuning.runner import TuneConfig

    cfg = TuneConfig(controller="stanley", speeds=(1.5, 2.0))
    names = [p.name for p in cfg.space().params]
    gains = {n: 1.0 for n in names}
    stages = [{"speed": v, "gains": gains, "baseline": {"gains": gains}} for v in (1.5, 2.0)]
    hist = [[{"evaluations": e, "best_so_far": 2.0 / e, "mean": 3.0 / e} for e in (1, 2, 3)]] * 2
    p = np.linspace(0.0, 30.0, 40)
    tr = {"x": p, "y": 0.0 * p, "progress": p, "e_y": 0.01 * np.sin(p)}
    metrics = {"mae_lateral_m": 0.01}
    rows = [Comparison("ai-formula", 1.5, "tuned", metrics, metrics, 30.0, {"stanley": tr, "tuned": tr}),
            Comparison("ai-formula", 1.5, "unseen", metrics, metrics, 30.0, {"stanley": tr, "tuned": tr})]
    figs = _figures(tmp_path, cfg, {"stages": stages, "history": hist}, rows, 1.5)
    assert set(figs) == {"convergence", "gains vs speed", "laps"}
    assert all(f.with_suffix(".pdf").is_file() for f in figs.values())
    table = [{"mode": "preset", "speed": 1.5, "controller": "thesis", "kind": "fitted", "metric": m,
              "ours": 1.0, "thesis": 1.1} for m in __import__("tuning.calibrate", fromlist=["x"]).CAL_METRICS]
    journal = [{"type": "generation", "evaluations": e, "best": 1.0 / e, "mean": 2.0 / e} for e in (4, 8)]
    (tmp_path / "cal").mkdir()
    plot_calibration(table, journal, tmp_path / "cal")
    t = {"t": p / 1.5, "v": 0 * p + 1.5, "omega": 0 * p, "x": p, "y": 0 * p, "phi": 0 * p}
    timeseries_figure({"thesis": t}, tmp_path / "ts.png", target_speed=1.5)
    trajectory_figure(load("ai-formula"), {"thesis": t}, tmp_path / "tr.png")
    _assert_units(saved_axes, 3 + 2 * 2 + 2 + 2)  # report 3 (+pdf), calibrate 2 (+pdf), ts and trajectory (+pdf)
    # convergence: the thin mean line of each stage has the colour of its legend entry (best so far)
    conv = saved_axes_figures(saved_axes, f"{tmp_path.name}/convergence.png").axes[0]
    legend = conv.get_legend()
    handle_colours = [matplotlib.colors.to_hex(h.get_color()) for h in legend.legend_handles]
    assert len(handle_colours) == 2 and len(set(handle_colours)) == 2
    line_colours = [matplotlib.colors.to_hex(ln.get_color()) for ln in conv.lines]
    assert sorted(line_colours) == sorted(handle_colours * 2)  # best-so-far and mean share the stage colour


def test_evaluate_cli_figures_have_units_and_style(saved_axes, tmp_path):
    from lanenav_gym.cli import main

    out = tmp_path / "ev"
    with matplotlib.rc_context():  # the style applies to the whole process: undo it after the test
        rc = main(["evaluate", "--controller", "thesis", "--speed", "1.5", "--set", "max_time_s=1.0",
                   "--out", str(out), "--style", "seaborn-v0_8-paper"])
        assert rc == 0
        _assert_units(saved_axes, 2)
        assert (out / "trajectory.pdf").is_file() and (out / "timeseries.pdf").is_file()
        fig = saved_axes_figures(saved_axes, "trajectory.png")
        assert fig.axes[0].xaxis.label.get_fontsize() == pytest.approx(
            matplotlib.style.library["seaborn-v0_8-paper"]["axes.labelsize"])
    assert main(["evaluate", "--out", str(tmp_path / "x"), "--style", str(tmp_path / "missing.mplstyle")]) == 2


def test_variants_of_one_controller_get_distinct_shades_in_a_stable_order():
    from lanenav_gym.plots import CONTROLLER_COLOURS, distinct_colours

    labels = ["thesis", "thesis@car_gains", "thesis@tuning", "stanley"]
    cols = distinct_colours(labels)
    assert cols["thesis"] == CONTROLLER_COLOURS["thesis"] and cols["stanley"] == CONTROLLER_COLOURS["stanley"]
    assert len(set(cols.values())) == 4
    assert distinct_colours(labels) == cols  # same labels, same colours
    assert distinct_colours(["thesis@tuning"])["thesis@tuning"] == CONTROLLER_COLOURS["thesis"]


@pytest.mark.slow
def test_reproduce_cli_figures_have_units(saved_axes, tmp_path):
    """`lanenav reproduce` (two controllers, one speed, full laps): every figure has units, PDF beside PNG."""
    from lanenav_gym.cli import main

    out = tmp_path / "rep"
    assert main(["reproduce", "--controllers", "thesis", "pure-pursuit", "--speeds", "2.0", "--workers", "1",
                 "--out", str(out)]) == 0
    _assert_units(saved_axes, 8)
    for stem in ("trajectory_v2.0", "timeseries_v2.0", "lateral_v2.0", "mae_lateral"):
        assert (out / f"{stem}.png").is_file() and (out / f"{stem}.pdf").is_file()
