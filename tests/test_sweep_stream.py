"""The sweep in bounded memory: draws.csv written chunk by chunk, a stopped sweep resumed, the estimate and
the memory refusal, draws from a calibration's uncertainty, and Ray running the same chunks."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import run_cli
from twin.analysis.sweep import parse_vary, plan_sweep
from twin.analysis.sweep_draws import (NON_NEGATIVE, POSITIVE, POSITIVE_FLOOR, Z95, draw_sets, draw_values,
                                       load_calibration, uncertainty_comment)
from twin.analysis.sweep_estimate import MEM_AVAILABLE_ENV
from twin.analysis.sweep_executors import Layout
from twin.analysis.sweep_stats import SweepStats
from twin.core import params
from twin.present.sweep_report import finished_rows, header
from twin.sim import scenarios

#: A fast sweep: the analytic plant's compiled single runs (about 2 ms a draw of 0.5 s here).
FAST = ["--plant", "analytic", "--vary", "Jp=10%", "--vary", "Kpp=20%", "--duration", "0.5", "--seed", "7"]
N = "3000"


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def start(*args):
    """``python -m twin ARGS`` in the background (stdout and stderr to pipes)."""
    return subprocess.Popen([sys.executable, "-m", "twin", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "MPLBACKEND": "Agg"})


def wait_for_rows(path, at_least: int, proc, timeout=120.0):
    """Wait until ``path`` holds ``at_least`` lines after its header (the sweep still running)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.is_file() and path.read_bytes().count(b"\n") > at_least:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError(f"{path} did not reach {at_least} rows")


def whole_chunk_counts(n: int, workers: int) -> set:
    """The numbers of rows a table of whole chunks can have."""
    from twin.analysis.sweep_executors import layout
    lay = layout(n, workers, "compiled")
    return {lay.chunk(k).stop for k in range(lay.count)}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "s"
    r = run_cli("sweep", *FAST, "--n", N, "--workers", "1", "--quiet", "--out", out)
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_sigint_keeps_every_finished_chunk_whole_and_says_how_to_resume(tmp_path, sig):
    """Ctrl-C or a kill's SIGTERM: the pool's processes ended, every finished chunk's rows whole."""
    out = tmp_path / "s"
    proc = start("sweep", *FAST, "--n", N, "--workers", "2", "--quiet", "--out", out)
    wait_for_rows(out / "draws.csv", 400, proc)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and f"continue with --resume {out}" in stderr
    text = (out / "draws.csv").read_bytes()
    assert text.endswith(b"\r\n")                                       # no half row
    table = rows(out / "draws.csv")
    assert all(len(r) == len(table[0]) for r in table)
    assert [int(r[0]) for r in table[1:]] == list(range(len(table) - 1))
    assert len(table) - 1 in whole_chunk_counts(int(N), 2) and 400 <= len(table) - 1 < int(N)
    state = json.loads((out / "sweep.json").read_text())
    assert state["complete"] is False and not (out / "summary.json").exists()
    # a new sweep into it, without --resume, would lose those rows: refused
    again = run_cli("sweep", *FAST, "--n", N, "--quiet", "--out", out)
    assert again.returncode == 2 and "did not finish" in again.stderr and "--resume" in again.stderr


def children(pid: int) -> list[int]:
    """The processes ``pid`` started (Linux /proc)."""
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as fh:
            out += [int(x) for x in fh.read().split()]
    return out


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads the processes from Linux /proc")
def test_the_pool_s_workers_end_with_a_killed_sweep(tmp_path):
    out = tmp_path / "s"
    proc = start("sweep", *FAST, "--n", N, "--workers", "2", "--quiet", "--out", out)
    wait_for_rows(out / "draws.csv", 100, proc)
    kids = children(proc.pid)
    assert len(kids) >= 2
    proc.kill()
    proc.communicate(timeout=60)
    end = time.monotonic() + 15
    while any(alive(k) for k in kids) and time.monotonic() < end:
        time.sleep(0.2)
    assert not any(alive(k) for k in kids)


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """A sweep killed (SIGKILL) mid-way: its directory, and the rows it kept."""
    out = tmp_path_factory.mktemp("killed") / "s"
    proc = start("sweep", *FAST, "--n", N, "--workers", "1", "--quiet", "--out", out)
    wait_for_rows(out / "draws.csv", 300, proc)
    proc.kill()
    proc.communicate(timeout=60)
    return out


def test_a_resume_with_another_seed_is_refused_in_one_sentence(killed, tmp_path):
    copy = tmp_path / "k"
    shutil.copytree(killed, copy)
    before = (copy / "draws.csv").read_bytes()
    argv = [a if a != "7" else "8" for a in FAST]
    r = run_cli("sweep", *argv, "--n", N, "--quiet", "--resume", copy)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert "--seed 7, this one with 8" in r.stderr
    assert (copy / "draws.csv").read_bytes() == before
    r = run_cli("sweep", *FAST, "--vary", "Dp=5%", "--n", N, "--quiet", "--resume", copy)
    assert r.returncode == 2 and "--vary" in r.stderr and r.stderr.strip().count("\n") == 0
    r = run_cli("sweep", *FAST, "--n", "10", "--quiet", "--resume", tmp_path / "nothing")
    assert r.returncode == 2 and "holds no sweep to continue" in r.stderr


def test_resume_finishes_a_killed_sweep_with_the_rows_of_an_uninterrupted_one(killed, uninterrupted):
    kept = rows(killed / "draws.csv")
    assert 300 <= len(kept) - 1 < int(N)
    r = run_cli("sweep", *FAST, "--n", N, "--workers", "2", "--resume", killed)
    assert r.returncode == 0, r.stderr
    assert "resuming" in r.stderr and "estimate:" in r.stderr and "before --resume" in r.stdout
    assert rows(killed / "draws.csv") == rows(uninterrupted / "draws.csv")
    s = json.loads((killed / "summary.json").read_text())
    whole = json.loads((uninterrupted / "summary.json").read_text())
    assert s["resumed"]["draws_before"] in whole_chunk_counts(int(N), 1)
    assert s["statistics"] == whole["statistics"] and s["worst_draws"] == whole["worst_draws"]
    assert s["nominal"] == whole["nominal"] and s["drivers"] == whole["drivers"]
    assert json.loads((killed / "sweep.json").read_text())["complete"] is True


def test_a_cut_table_is_cut_back_to_whole_chunks(uninterrupted, tmp_path):
    path = tmp_path / "draws.csv"
    text = (uninterrupted / "draws.csv").read_bytes()
    lines = text.split(b"\r\n")
    head = lines[0].decode().split(",")
    lay = Layout(int(N), 16, 250)
    path.write_bytes(b"\r\n".join(lines[:1 + 300]) + b"\r\n" + lines[301][:17])     # 300 rows and half of one
    assert finished_rows(path, head, lay) == 266                                    # chunks 0 (16) and 1 (250)
    assert path.read_bytes() == b"\r\n".join(lines[:1 + 266]) + b"\r\n"


def test_the_estimate_is_printed_and_the_summary_names_what_drove_the_error(uninterrupted, tmp_path):
    r = run_cli("sweep", *FAST, "--n", "60", "--workers", "1", "--out", tmp_path / "s")
    assert r.returncode == 0, r.stderr
    line = [x for x in r.stderr.splitlines() if x.startswith("sweep: estimate:")]
    assert len(line) == 1 and "44 more draws in about" in line[0] and "peak memory about" in line[0], r.stderr
    s = json.loads((uninterrupted / "summary.json").read_text())
    assert s["estimate"]["timed_draws"] == 16 and s["estimate"]["peak_bytes"] > 0
    assert s["drivers"][0]["name"] == "Kpp" and s["drivers"][0]["rank_correlation"] < -0.8   # Kpp: the pitch thrust
    assert len(s["drivers"][0]["worst_draws_position"]) == 5
    assert "the error follows most Kpp" in r.stdout
    small = run_cli("sweep", *FAST, "--n", "8", "--workers", "1", "--out", tmp_path / "small")
    assert small.returncode == 0, small.stderr
    assert "estimate: all 8 draws ran in the timed first chunk" in small.stderr, small.stderr   # no "0 more draws"


def test_a_sweep_that_cannot_fit_the_memory_is_refused_naming_ray(tmp_path):
    out = tmp_path / "s"
    r = run_cli("sweep", *FAST, "--n", "100", "--workers", "2", "--quiet", "--out", out,
                env={MEM_AVAILABLE_ENV: "50"})
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert "more than the 50 MB this machine has available" in r.stderr and "--executor ray" in r.stderr
    assert not (out / "draws.csv").exists()


def test_statistics_of_a_large_sweep_keep_every_sth_draw_for_percentiles():
    rng = np.random.default_rng(0)
    cols = [parse_vary("Jp=10%")]
    st = SweepStats(cols, [0.02], 1000, keep=100)
    x = rng.uniform(size=1000)
    for a in range(0, 1000, 137):               # chunks that do not line up with the kept draws
        b = min(1000, a + 137)
        m = {"rms_error_deg_total": x[a:b], "failed": np.zeros(b - a), "fail_time_s": np.full(b - a, np.nan)}
        st.add(range(a, b), np.full((b - a, 1), 0.02), m)
    s = st.statistics()["rms_error_deg_total"]
    assert s["count"] == 1000 and s["mean"] == pytest.approx(x.mean(), rel=1e-12)
    assert s["std"] == pytest.approx(x.std(), rel=1e-10) and s["max"] == x.max() and s["min"] == x.min()
    assert s["p50"] == pytest.approx(np.median(x[::10]), rel=1e-12) and st.stride == 10
    assert list(st.top_idx) == list(np.argsort(-x, kind="stable")[:5])


# -- draws from a calibration ---------------------------------------------------------------------------
NAMES = ["Jp", "Dp", "Kpp"]
STD_REL = np.array([0.05, 0.2, 0.1])
CORR = np.array([[1.0, 0.6, -0.3], [0.6, 1.0, 0.2], [-0.3, 0.2, 1.0]])


def calibration_file(tmp_path, std_rel=STD_REL, corr=CORR, name="cal", names=NAMES):
    """A set as 'aero-twin calibrate' writes it: the quanser set with a covariance of ``names`` (Jp, Dp, Kpp)."""
    p = params.load("quanser")
    value = np.array([getattr(p, k) for k in names])
    path = tmp_path / f"{name}.toml"
    path.write_text(params.to_toml(p.replace(name=name)) + uncertainty_comment(names, value, std_rel * np.abs(value), corr))
    return path, value


def test_draws_from_a_calibration_have_its_covariance(tmp_path):
    path, value = calibration_file(tmp_path)
    nominal, prior = load_calibration(path)
    assert prior.names == tuple(NAMES) and prior.correlated and nominal.name == "cal"
    x = draw_values(nominal, [], 20000, seed=5, prior=prior)
    assert x.shape == (20000, 3)
    np.testing.assert_allclose(x.mean(axis=0), value, rtol=0.01)
    np.testing.assert_allclose(x.std(axis=0), STD_REL * np.abs(value), rtol=0.03)
    np.testing.assert_allclose(np.corrcoef(x.T), CORR, atol=0.03)
    # per index: a chunk drawn alone is the same rows
    np.testing.assert_array_equal(draw_values(nominal, [], 300, seed=5, start=1500, prior=prior), x[1500:1800])
    # with --vary: its columns first, unchanged by the calibration's
    v = [parse_vary("Kyy=10%")]
    both = draw_values(nominal, v, 50, seed=5, prior=prior)
    np.testing.assert_array_equal(both[:, :1], draw_values(nominal, v, 50, seed=5))
    np.testing.assert_array_equal(both[:, 1:], x[:50])


def test_clipping_keeps_drawn_values_physical(tmp_path):
    """A mass (positive) and a friction (not negative) drawn wide: the draws below are clipped; a thrust gain is signed."""
    path, value = calibration_file(tmp_path, std_rel=np.array([0.8, 1.5, 0.1]), corr=np.eye(3), name="wide",
                                   names=["m", "Dp", "Kpp"])
    nominal, prior = load_calibration(path)
    x = draw_values(nominal, [], 4000, seed=1, prior=prior)
    assert "m" in POSITIVE and "Dp" in NON_NEGATIVE
    assert x[:, 0].min() == POSITIVE_FLOOR * value[0] and x[:, 1].min() == 0.0
    assert np.mean(x[:, 1] == 0.0) == pytest.approx(0.25, abs=0.03)     # P(N(1, 1.5) < 0) = 0.25
    assert x[:, 2].min() < value[2]                                       # Kpp: signed, not clipped
    draw_sets(nominal, list(prior.normals), x[:200])          # every draw a valid set


def test_the_shipped_set_gives_a_diagonal_from_its_intervals():
    nominal, prior = load_calibration("real-aero")
    assert not prior.correlated and "correlations are absent" in prior.origin
    assert np.array_equal(prior.correlation, np.eye(len(prior.names)))
    dp = prior.normals[prior.names.index("Dp")]
    assert dp.mean == nominal.Dp and dp.std == pytest.approx((0.002822 - 0.001084) / (2 * Z95), rel=1e-9)


def test_a_sweep_from_a_calibration_writes_a_column_per_drawn_parameter(tmp_path):
    path, value = calibration_file(tmp_path)
    out = tmp_path / "s"
    r = run_cli("sweep", "--plant", "analytic", "--from-calibration", path, "--vary", "Kyy=5%", "--n", "40",
                "--duration", "0.5", "--seed", "3", "--workers", "1", "--quiet", "--out", out)
    assert r.returncode == 0, r.stderr
    table = rows(out / "draws.csv")
    assert table[0][:5] == ["draw", "Kyy", "Jp", "Dp", "Kpp"]
    nominal, prior = load_calibration(path)
    x = draw_values(nominal, [parse_vary("Kyy=5%")], 40, seed=3, prior=prior)
    np.testing.assert_array_equal(np.array([[float(c) for c in row[1:5]] for row in table[1:]]), x)
    s = json.loads((out / "summary.json").read_text())
    assert s["params"] == "cal" and s["from_calibration"]["correlated"] is True
    assert set(s["from_calibration"]["parameters"]) == set(NAMES) and {d["name"] for d in s["drivers"]} == {"Kyy", *NAMES}
    assert "Jp, Dp, Kpp from the calibration" in r.stdout
    r = run_cli("sweep", "--plant", "analytic", "--from-calibration", path, "--vary", "Dp=5%", "--n", "4", "--quiet",
                "--out", tmp_path / "x")
    assert r.returncode == 2 and "more than once (and --from-calibration draws it)" in r.stderr
    r = run_cli("sweep", "--from-calibration", "paper", "--n", "4", "--quiet", "--out", tmp_path / "y")
    assert r.returncode == 2 and "records neither a covariance nor a 95 % interval" in r.stderr


def test_calibrate_records_the_covariance_the_sweep_draws_from(tmp_path):
    from test_replay import write_twin_csv
    truth = params.load("quanser").replace(Kpp=0.0017, Ksp=0.012)
    tp = tmp_path / "truth.toml"
    params.save(truth, tp)
    write_twin_csv(tmp_path / "fit.csv", params=str(tp), duration=2.0)
    write_twin_csv(tmp_path / "held.csv", params=str(tp), duration=1.0)
    out = tmp_path / "stand.toml"
    r = run_cli("calibrate", tmp_path / "fit.csv", "--holdout", tmp_path / "held.csv", "--free", "Kpp,Ksp",
                "--params", "quanser", "--out", out, "--step-ms", "2", "--max-evaluations", "4", "--quiet")
    assert r.returncode == 0, r.stderr
    assert params.load(out).name == "stand"                                # the file still loads as a set
    nominal, prior = load_calibration(out)
    assert prior.correlated and prior.names == ("Kpp", "Ksp")
    assert prior.correlation.shape == (2, 2) and abs(prior.correlation[0, 1]) <= 1.0
    kpp = prior.normals[0]
    assert kpp.mean == nominal.Kpp                                       # the sources' interval is the same fit's
    assert f"95 % interval [{kpp.mean - Z95 * kpp.std:.4g}, {kpp.mean + Z95 * kpp.std:.4g}]" in nominal.sources["Kpp"]


# -- Ray --------------------------------------------------------------------------------------------------
@pytest.mark.ray
def test_ray_runs_the_same_chunks_and_writes_the_same_rows(tmp_path):
    pytest.importorskip("ray")
    argv = [*FAST, "--n", "300", "--quiet"]
    local = run_cli("sweep", *argv, "--workers", "2", "--out", tmp_path / "local")
    assert local.returncode == 0, local.stderr
    env = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    remote = run_cli("sweep", *argv, "--workers", "2", "--executor", "ray", "--out", tmp_path / "ray", env=env,
                     timeout=600)
    assert remote.returncode == 0, remote.stderr
    assert rows(tmp_path / "ray" / "draws.csv") == rows(tmp_path / "local" / "draws.csv")
    s = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert s["executor"] == "ray" and s["chunks"] == json.loads((tmp_path / "local" / "summary.json").read_text())["chunks"]


def test_a_plan_s_chunks_are_the_draws_in_order():
    plan = plan_sweep(scenarios.load("case1"), "pid", [parse_vary("Jp=10%")], 1000, 1, plant="analytic", workers=2)
    lay = plan.layout
    assert lay.first == 16 and lay.size == 123 and lay.count == 9
    covered = [i for k in range(lay.count) for i in lay.chunk(k)]
    assert covered == list(range(1000)) and lay.chunks_done(16 + 123 * 2 + 5) == 3
    job = plan.job(0)
    assert job.indices[:2] == (-1, 0) and job.sets[0] is plan.nominal
    assert header(plan.columns, ["rms_error_deg_total"]) == ["draw", "Jp", "rms_error_deg_total"]
