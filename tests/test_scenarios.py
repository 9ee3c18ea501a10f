"""Scenarios: the paper's cases as printed, TOML round trip, refusals naming the field."""

from __future__ import annotations

import math

import numpy as np
import pytest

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
