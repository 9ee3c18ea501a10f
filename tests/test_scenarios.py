"""Scenarios: the paper's cases as printed, TOML round trip, refusals naming the field."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli
import tomli_w

from twin.sim import scenarios
from twin.core.errors import UserError


def test_case1_is_the_paper_section_4_1():
    sc = scenarios.load("case1")
    assert sc.duration_s == 60.0 and sc.params == "paper" and sc.controller_params == "paper"
    r, rd, rdd = sc.reference.at(1.3)
    assert r[0] == pytest.approx(math.radians(10) * math.cos(1.3))
    assert r[1] == pytest.approx(math.radians(45) * math.sin(1.3 / 4))
    assert rdd[0] == pytest.approx(-math.radians(10) * math.cos(1.3))
    assert sc.disturbance.kind == "acceleration" and sc.disturbance.pitch == 0.5 and sc.disturbance.yaw == 0.5
    lp = sc.learning.pitch
    assert (lp.k1_0, lp.k2_0, lp.k1_des, lp.k2_des, lp.alpha_1, lp.alpha_2, lp.alpha_d) == (5, 3, 4, 4, 1, 1, 1)
    np.testing.assert_array_equal(sc.initial_state, np.zeros(4))
    assert sc.realism.ideal


def test_case2_is_a_set_point_and_case3_the_experiment():
    r, rd, _ = scenarios.load("case2").reference.at(17.0)
    np.testing.assert_allclose(r, np.radians([-10, 45]))
    np.testing.assert_array_equal(rd, [0, 0])
    sc3 = scenarios.load("case3")
    assert sc3.reference.at(0.5)[0][0] == pytest.approx(math.radians(10) * math.sin(0.5))
    assert sc3.learning.pitch.k1_des == 550 and sc3.learning.yaw.k1_des == 50 and sc3.learning.pitch.k1_0 == 8
    assert sc3.realism.encoder_counts == (2048, 4096) and sc3.realism.rate_from_encoder
    assert sc3.params == "quanser"


@pytest.mark.parametrize("name", scenarios.BUILTIN)
def test_round_trip(tmp_path, name):
    sc = scenarios.load(name)
    path = tmp_path / f"{name}.toml"
    scenarios.save(sc, path)
    back = scenarios.load(path)
    assert scenarios.to_dict(back) == scenarios.to_dict(sc)
    for t in (0.0, 1.7, 33.3):
        for a, b in zip(back.reference.at(t), sc.reference.at(t)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def _file(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, needle", [
    ('duration_s = -1\n', "duration_s"),
    ('duration_s = 10\nwhatever = 3\n', "whatever"),
    ('duration_s = 10\n[reference.pitch]\nkind = "square"\n', "kind"),
    ('duration_s = 10\n[reference.pitch]\namplitude_deg = "ten"\n', "amplitude_deg"),
    ('duration_s = 10\n[disturbance]\nkind = "force"\n', "disturbance.kind"),
    ('duration_s = 10\n[realism]\nencoder_counts = [2048]\n', "encoder_counts"),
    ('duration_s = 10\n[learning.pitch]\nk1_0 = nan\n', "k1_0"),
    ('duration_s = 10\n[learning.pitch]\nalpha_d = -1.0\n', "alpha_d"),
    ('[initial_state\n', "not valid TOML"),
])
def test_bad_scenarios_name_the_field(tmp_path, text, needle):
    path = _file(tmp_path, text)
    with pytest.raises(UserError) as exc:
        scenarios.load(path)
    assert needle in str(exc.value) and str(path) in str(exc.value)


# -- every controller is configured by its own table -------------------------------------------------
def test_the_builtin_cases_state_the_baselines_they_use():
    """The cases' [pid] and [lqr] are written out: pole placement at 3 rad/s, 0.7, and Quanser's Q, R."""
    from controllers.lqr import LqrConfig
    from controllers.pid import PidConfig
    for name in scenarios.BUILTIN:
        doc = tomllib.loads((Path(scenarios.__file__).parent / "scenario_files" / f"{name}.toml").read_text())
        assert doc["pid"] == {"omega": [3.0, 3.0], "zeta": [0.7, 0.7]}, name
        assert doc["lqr"] == {"q": [200.0, 75.0, 0.0, 0.0], "r": [0.005, 0.005], "reference_rate": True}, name
        sc = scenarios.load(name)     # the values are the defaults, so no figure of run/compare/reproduce moves
        assert sc.config_for("pid") == PidConfig() and sc.config_for("lqr") == LqrConfig()


def test_every_registered_controller_has_a_table_that_round_trips(tmp_path):
    from controllers.registry import CONTROLLERS
    text = ('duration_s = 1\n[pid]\nomega = [2.0, 4.5]\nzeta = [0.9, 0.6]\ntracking_time_s = 0.25\n'
            '[lqr]\nq = [100.0, 50.0, 1.0, 2.0]\nr = [0.01, 0.02]\nreference_rate = false\n'
            '[learning]\naccel_filter_hz = 25.0\n[policy]\npolicy = "mymod:act"\nrate_hz = 100.0\n')
    sc = scenarios.load(_file(tmp_path, text))
    assert sc.config_for("policy").policy == "mymod:act" and sc.config_for("policy").rate_hz == 100.0
    assert set(sc.controller_configs) == set(CONTROLLERS)
    assert sc.config_for("pid").omega == (2.0, 4.5) and sc.config_for("pid").tracking_time_s == 0.25
    assert sc.config_for("lqr").q == (100.0, 50.0, 1.0, 2.0) and sc.config_for("lqr").reference_rate is False
    assert sc.learning is sc.config_for("learning") and sc.learning.accel_filter_hz == 25.0
    doc = scenarios.to_dict(sc)
    assert all(name in doc for name in CONTROLLERS)
    path = tmp_path / "back.toml"
    scenarios.save(sc, path)
    back = scenarios.load(path)
    assert back.controller_configs == sc.controller_configs
    with pytest.raises(UserError, match="unknown controller 'mpc'"):
        sc.config_for("mpc")


def _rms(sc, controller):
    from twin.sim.experiment import run_scenario
    s = run_scenario(sc, controller, "analytic", duration=6.0).summary
    return s["rms_error_deg"]["pitch"], s["rms_error_deg"]["yaw"]


@pytest.mark.parametrize("controller, table", [
    ("pid", "[pid]\nomega = [1.5, 1.5]\n"),                          # slower poles: a larger tracking error
    ("lqr", "[lqr]\nq = [20.0, 7.5, 0.0, 0.0]\n"),                   # a tenth of Quanser's angle weights
    ("learning", "[learning.pitch]\nk1_0 = 1.0\nk2_0 = 1.0\n[learning.yaw]\nk1_0 = 1.0\nk2_0 = 1.0\n"),
])
def test_a_controllers_table_changes_its_run(tmp_path, controller, table):
    """The scenario's own table reaches the controller of `run`: a different setting, a different RMS."""
    base = scenarios.load("case1")
    text = tomllib.loads(tomli_w.dumps(scenarios.to_dict(base)))
    text.pop(controller)
    changed = scenarios.load(_file(tmp_path, tomli_w.dumps(text) + table))
    assert changed.config_for(controller) != base.config_for(controller)
    rms_base, rms_changed = _rms(base, controller), _rms(changed, controller)
    for a, b in zip(rms_base, rms_changed):
        assert b > 1.2 * a, (controller, rms_base, rms_changed)   # weaker settings track worse, on both axes


@pytest.mark.parametrize("table, key", [("learning", "gain"), ("pid", "kp"), ("lqr", "k")])
def test_an_unknown_key_in_a_controllers_table_is_one_sentence(tmp_path, table, key):
    path = _file(tmp_path, f"duration_s = 10\n[{table}]\n{key} = 1.0\n")
    with pytest.raises(UserError) as exc:
        scenarios.load(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path} [{table}].{key} is not a known field (known: ") and msg.count("\n") == 0


def test_scenario_check_shows_every_controllers_table(tmp_path):
    path = _file(tmp_path, "duration_s = 10\n[pid]\nomega = [2.0, 2.5]\n")
    r = run_cli("scenario", "check", path)
    assert r.returncode == 0, r.stderr
    assert "[pid] omega = [2.0, 2.5], zeta = [0.7, 0.7]" in r.stdout
    assert "[lqr] (the defaults) q = [200.0, 75.0, 0.0, 0.0]" in r.stdout and "[learning] (the defaults)" in r.stdout
