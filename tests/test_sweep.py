"""The sweep: option parsing and refusals, the draws, the table, summary and figures, executors, the CLI."""

from __future__ import annotations

import csv
import json
import os
import warnings

import numpy as np
import pytest
from conftest import run_cli

from twin.core import params

from twin.sim import scenarios
from twin.cli import main as cli_main
from twin.core.errors import UserError
from twin.sim.experiment import controller_for
from twin.sim.loop import run_loop
from twin.plants.plant_registry import make_plant
from twin.core.summary import summarize
from twin.analysis.sweep import FIGURES, Variation, draw_sets, draw_values, parse_vary, run_sweep, worst_draws
from twin.present.sweep_report import write_outputs

VARY = [Variation("Jp", 0.2), Variation("Kpp", 0.3)]


def test_parse_vary():
    assert parse_vary("Jp=20%") == Variation("Jp", 0.2)
    assert parse_vary(" Kyy = 7.5 % ") == Variation("Kyy", 0.075)


@pytest.mark.parametrize("text, says", [
    ("Jq=20%", "not a parameter"), ("Jp=0%", "above 0 and below 100"), ("Jp=100%", "above 0 and below 100"),
    ("Jp=-5%", "above 0 and below 100"), ("Jp=abc%", "not a number"), ("Jp=20", "NAME=PERCENT%"),
    ("Jp", "NAME=PERCENT%"), ("Jp=nan%", "above 0 and below 100"),
])
def test_parse_vary_refuses(text, says):
    with pytest.raises(UserError, match=says):
        parse_vary(text)


def test_draws_are_reproducible_bounded_and_independent_of_chunking():
    p = params.load("paper")
    a = draw_values(p, VARY, 400, seed=3)
    assert np.array_equal(a, draw_values(p, VARY, 400, seed=3))
    assert not np.array_equal(a, draw_values(p, VARY, 400, seed=4))
    for j, v in enumerate(VARY):
        rel = a[:, j] / getattr(p, v.name) - 1.0
        assert np.all(np.abs(rel) <= v.fraction) and np.abs(rel).max() > 0.9 * v.fraction
    assert abs(np.corrcoef(a[:, 0], a[:, 1])[0, 1]) < 0.15  # drawn independently
    sets = draw_sets(p, VARY, a[:3])
    assert sets[1].Jp == a[1, 0] and sets[1].Kpp == a[1, 1] and sets[1].Jy == p.Jy and sets[1].name == "paper-draw1"


def test_draws_refuse_a_zero_nominal_and_repeats():
    with pytest.raises(UserError, match="nominal value .* is 0"):
        draw_values(params.load("paper"), [Variation("Ksp", 0.2)], 4, 0)
    with pytest.raises(UserError, match="more than once"):
        draw_values(params.load("paper"), [Variation("Jp", 0.2), Variation("Jp", 0.1)], 4, 0)


def test_an_invalid_draw_is_named():
    p = params.load("paper")  # Jy must exceed Jp/2 for the MuJoCo beam: the second draw has Jp = 2.5 Jy
    values = np.array([[p.Jp * 1.0], [p.Jy * 2.5]])
    with pytest.raises(UserError, match="draw 1 .*Jp=.* is not a valid parameter set"):
        draw_sets(p, [Variation("Jp", 0.99)], values)


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    sc = scenarios.load("case1")
    out = tmp_path_factory.mktemp("sweep")
    res = run_sweep(sc, "learning", VARY, 7, seed=11, plant="analytic", params="quanser", controller_params="paper",
                    duration=1.0, workers=1)
    files = write_outputs(res, sc, "learning", "analytic", VARY, out, params="quanser", controller_params="paper")
    return sc, res, files, out


def test_table_has_one_row_per_draw_with_the_figures(small_sweep):
    sc, res, files, out = small_sweep
    with open(files["table"]) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 7
    cols = list(rows[0])
    assert cols[:3] == ["draw", "Jp", "Kpp"]
    assert cols[3:3 + len(FIGURES)] == list(FIGURES)
    assert [c for c in cols if c.startswith("final_")] == ["final_k_p1", "final_k_p2", "final_k_y1", "final_k_y2",
                                                           "final_dhat_p", "final_dhat_y", "final_c_p", "final_c_y",
                                                           "final_e2dot_p", "final_e2dot_y"]
    assert [int(r["draw"]) for r in rows] == list(range(7))
    np.testing.assert_array_equal([float(r["Jp"]) for r in rows], res.values[:, 0])


def test_each_row_is_the_single_run_of_that_draw(small_sweep):
    """Rows 0 and 5 against run_loop of their parameter sets (the twin on quanser, the belief paper)."""
    sc, res, files, out = small_sweep
    nominal, belief = params.load("quanser"), params.load("paper")
    sets = draw_sets(nominal, VARY, res.values)
    for i in (0, 5):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plant = make_plant("analytic", sets[i], control_period=sc.control_period, disturbance=sc.disturbance)
            rec = run_loop(plant, controller_for(sc, "learning", belief, sc.control_period), sc.reference, 1.0,
                           initial_state=sc.initial_state, meta={"v_max": sets[i].v_max}).recording
        s = summarize(rec, 0.0)
        assert res.metrics["rms_error_deg_pitch"][i] == pytest.approx(s["rms_error_deg"]["pitch"], rel=1e-9)
        assert res.metrics["rms_error_deg_yaw"][i] == pytest.approx(s["rms_error_deg"]["yaw"], rel=1e-9)
        assert res.metrics["final_k_p1"][i] == pytest.approx(s["final_gains"]["k_p1"], rel=1e-9)
    assert len(set(np.round(res.metrics["rms_error_deg_pitch"], 12))) == 7  # each draw its own result


def test_summary_and_figures(small_sweep):
    sc, res, files, out = small_sweep
    doc = json.loads((out / "summary.json").read_text())
    assert doc["n"] == 7 and doc["seed"] == 11 and doc["params"] == "quanser" and doc["controller_params"] == "paper"
    assert doc["vary"]["Jp"]["fraction"] == 0.2 and doc["vary"]["Kpp"]["nominal"] == params.load("quanser").Kpp
    stats = doc["statistics"]["rms_error_deg_pitch"]
    assert stats["count"] == 7 and stats["min"] <= stats["p50"] <= stats["max"]
    assert stats["max"] == pytest.approx(float(np.max(res.metrics["rms_error_deg_pitch"])))
    assert doc["failed"] == 0 and doc["nominal"]["rms_error_deg_pitch"] > 0
    worst = [w["draw"] for w in doc["worst_draws"]]
    assert worst == worst_draws(res.metrics) and len(worst) == 5
    totals = res.metrics["rms_error_deg_total"]
    assert totals[worst[0]] == totals.max()
    for kind in ("error_distribution", "worst_draws", "error_vs_parameters"):
        png = out / f"{kind}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        assert doc["files"][kind] == png.name


def test_process_pool_gives_the_same_table(small_sweep):
    sc, res, files, out = small_sweep
    pooled = run_sweep(sc, "learning", VARY, 7, seed=11, plant="analytic", params="quanser",
                       controller_params="paper", duration=1.0, workers=2)
    for k in FIGURES:
        np.testing.assert_array_equal(pooled.metrics[k], res.metrics[k], err_msg=k)


@pytest.mark.ray
def test_ray_executor_on_a_local_instance(small_sweep):
    pytest.importorskip("ray")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # loopback only
    import ray

    sc, res, files, out = small_sweep
    ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False)
    try:
        remote = run_sweep(sc, "learning", VARY, 7, seed=11, plant="analytic", params="quanser",
                           controller_params="paper", duration=1.0, executor="ray")
    finally:
        ray.shutdown()
    for k in FIGURES:
        np.testing.assert_array_equal(remote.metrics[k], res.metrics[k], err_msg=k)
    assert remote.summary["executor"] == "ray"


def test_cli_end_to_end_on_mujoco(tmp_path, capsys):
    out = tmp_path / "s"
    code = cli_main(["sweep", "--scenario", "case1", "--controller", "pid", "--vary", "Dp=40%", "--vary", "Kyy=10%",
                     "--n", "4", "--seed", "2", "--duration", "0.4", "--workers", "2", "--quiet", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "4 draws of Dp=40%, Kyy=10%" in printed and "0 failed" in printed
    with open(out / "draws.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and "final_integ_p" in rows[0]
    doc = json.loads((out / "summary.json").read_text())
    assert doc["plant"] == "mujoco" and doc["controller"] == "pid" and doc["workers"] == 2
    assert all((out / f).is_file() for f in ("error_distribution.png", "worst_draws.png", "error_vs_parameters.png"))


@pytest.mark.parametrize("argv, says", [
    (["--vary", "Jz=20%"], "'Jz' is not a parameter"),
    (["--vary", "Jp=150%"], "above 0 and below 100"),
    (["--vary", "Jp=twenty%"], "not a number"),
    ([], "at least one --vary"),
    (["--vary", "Jp=20%", "--n", "0"], "--n must be a positive"),
    (["--vary", "Ksp=20%"], "nominal value"),
    (["--vary", "Jp=20%", "--scenario", "nowhere.toml"], "neither a built-in"),
])
def test_cli_refusals_are_one_sentence_and_exit_2(argv, says, tmp_path):
    proc = run_cli("sweep", *argv, "--out", tmp_path / "x", "--quiet", timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert says in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0


@pytest.mark.parametrize("plant, controller", [("mujoco", "learning"), ("mujoco", "pid"), ("analytic", "lqr")])
def test_the_batch_and_the_compiled_single_runs_give_the_same_figures(plant, controller):
    """The two ways of running a chunk (twin.analysis.sweep.run_job): one batch, or one compiled run per draw."""
    sc = scenarios.load("case1")
    runs = {engine: run_sweep(sc, controller, VARY, 5, seed=3, plant=plant, params="quanser", controller_params="paper",
                              duration=1.2, workers=1, engine=engine) for engine in ("batch", "compiled")}
    assert runs["batch"].summary["engine"] == "batch" and runs["compiled"].summary["engine"] == "compiled"
    a, b = runs["batch"].metrics, runs["compiled"].metrics
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_allclose(b[k], a[k], rtol=1e-9, atol=1e-12, err_msg=k)
    for k in runs["batch"].nominal:
        assert runs["compiled"].nominal[k] == pytest.approx(runs["batch"].nominal[k], rel=1e-9, abs=1e-12, nan_ok=True)


def test_a_diverging_draw_fails_alike_on_both_engines():
    sc = scenarios.load("case1").replace(initial_state=(0.0, 0.0, 0.0, 1e200))
    runs = {engine: run_sweep(sc, "lqr", VARY, 3, seed=1, plant="mujoco", duration=0.2, workers=1, engine=engine)
            for engine in ("batch", "compiled")}
    a, b = runs["batch"].metrics, runs["compiled"].metrics
    assert np.all(a["failed"] == 1) and np.all(b["failed"] == 1)
    for k in a:
        np.testing.assert_allclose(b[k], a[k], rtol=1e-9, atol=1e-12, err_msg=k)


def test_an_unknown_sweep_engine_is_refused():
    with pytest.raises(UserError, match="unknown sweep engine 'gpu'"):
        run_sweep(scenarios.load("case1"), "lqr", VARY, 2, seed=1, engine="gpu")


def _stiff_set(tmp_path, dy):
    """The paper's set with a yaw friction so large against Jy that RK4 at 1 kHz diverges for some
    draws (D/J h beyond RK4's stability bound): a real failure, not a forced one. The yaw, because it
    has no stop: a diverging pitch meets its stops, which hold it."""
    from twin.core import params
    path = tmp_path / f"stiff-{dy:g}.toml"
    params.save(params.load("paper").replace(Dy=dy), path)
    return path


def test_a_sweep_in_which_every_draw_fails_is_an_error_and_writes_nothing_that_looks_done(cli, tmp_path):
    out = tmp_path / "all-failed"
    r = cli("sweep", "--plant", "analytic", "--params", _stiff_set(tmp_path, 500.0), "--vary", "Dy=10%", "--n", "4",
            "--workers", "1", "--duration", "0.05", "--quiet", "--out", out)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "every one of the 4 draws failed" in lines[0] and "non-finite" in lines[0]
    assert not (out / "summary.json").exists() and not (out / "draws.csv").exists()


def test_a_sweep_in_which_some_draws_fail_counts_them_with_the_reason(cli, tmp_path):
    out = tmp_path / "some-failed"
    r = cli("sweep", "--plant", "analytic", "--params", _stiff_set(tmp_path, 100.0), "--vary", "Dy=50%", "--n", "8",
            "--workers", "1", "--duration", "0.05", "--quiet", "--out", out)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    f = s["failures"]
    assert 0 < f["count"] < 8 and f["count"] == s["failed"] and "non-finite" in f["reason"]
    with open(out / "draws.csv") as fh:
        rows = list(csv.DictReader(fh))
    failed_rows = [int(row["draw"]) for row in rows if float(row["failed"]) > 0]
    assert failed_rows == f["draws"]
    assert 0 < f["fail_time_s"]["min"] <= f["fail_time_s"]["max"] <= 0.05
    # the draws that failed are those with the largest friction (the stiffest): the reason is the physics
    dy = {int(row["draw"]): float(row["Dy"]) for row in rows}
    assert min(dy[i] for i in failed_rows) > max(dy[i] for i in dy if i not in failed_rows)
    assert f"{f['count']} of 8 draws failed" in r.stdout


def test_the_error_against_parameter_figure_keeps_its_tick_labels_apart(tmp_path):
    """h_cm drawn within ±5 % of 0.0036 m: its panel's tick labels (0.00345, 0.00350, ...) ran into each other.
    Drawn here, every panel's x tick labels lie side by side without overlapping."""
    import matplotlib
    matplotlib.use("Agg")
    from twin.analysis.sweep import Variation
    from twin.present.sweep_report import parameter_figure
    rng = np.random.default_rng(0)
    values = np.column_stack([0.003558 * (1 + rng.uniform(-0.05, 0.05, 40)), 2.2e-6 * (1 + rng.uniform(-0.2, 0.2, 40))])
    metrics = {"rms_error_deg_pitch": rng.uniform(0, 1, 40), "rms_error_deg_yaw": rng.uniform(0, 1, 40)}
    import matplotlib.pyplot as plt
    figures = []
    original = plt.Figure.savefig

    def keep(fig, *a, **k):
        figures.append(fig)
        return original(fig, *a, **k)
    plt.Figure.savefig = keep
    try:
        parameter_figure([Variation("h_cm", 0.05), Variation("tail.kf_fwd", 0.2)], values, metrics,
                         tmp_path / "p.png", "test")
    finally:
        plt.Figure.savefig = original
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    fig = figures[0]
    renderer = FigureCanvasAgg(fig).get_renderer()          # the figure is closed once saved
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels() if t.get_text()
                 and ax.get_xlim()[0] <= t.get_position()[0] <= ax.get_xlim()[1]]
        assert len(boxes) >= 2
        boxes.sort(key=lambda b: b.x0)
        for left, right in zip(boxes, boxes[1:]):
            assert left.x1 < right.x0, (ax.get_xlabel(), [t.get_text() for t in ax.get_xticklabels()])
