"""Eq. (24) of the paper and its Routh-Hurwitz form (23), for the paper's own gain choices."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from controllers.learning import AxisLearning, LearningConfig, LearningController
from controllers.stability import (StabilityWarning, axis_stability, check_stability, eq24_margin,
                                   routh_coefficients)
from twin.core import params


def test_case_i_ii_margins_by_hand():
    """Cases I and II: k(0) = (5, 3), k_des = (4, 4), alpha_d = 1 on both axes.

    margin = 4*1 + (5 + 3*4 - 4)*1 + 5*3 = 4 + 13 + 15 = 32.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error")              # no warning for a satisfied condition
        rep = check_stability(LearningConfig.paper_simulation())
    assert rep.pitch.margin == pytest.approx(32.0) and rep.yaw.margin == pytest.approx(32.0)
    assert rep.satisfied and rep.pitch.hurwitz and rep.margins == {"pitch": 32.0, "yaw": 32.0}


def test_case_iii_pitch_fails_eq24():
    """Case III: k(0) = 8, k2des = 50, alpha_d = 1; k1des = 550 (pitch), 50 (yaw).

    pitch: 50 + (8 + 8*50 - 550) + 64 = 50 - 142 + 64 = -28  -> the paper's own pitch gains fail (24);
    yaw:   50 + (8 + 400 - 50) + 64 = 472.
    """
    with pytest.warns(StabilityWarning, match="pitch margin -28"):
        rep = check_stability(LearningConfig.paper_experiment())
    assert rep.pitch.margin == pytest.approx(-28.0) and rep.yaw.margin == pytest.approx(472.0)
    assert not rep.pitch.satisfied and rep.yaw.satisfied and not rep.satisfied
    assert rep.pitch.max_real_root > 0 > rep.yaw.max_real_root
    # Routh form of Eq. (23): a1 = 9, a2 = 8 + 50 = 58, a3 = 550; 9*58 - 550 = -28
    assert (rep.pitch.a1, rep.pitch.a2, rep.pitch.a3) == (9.0, 58.0, 550.0)
    assert rep.pitch.routh == pytest.approx(-28.0)


def test_controller_warns_on_a_failing_configuration():
    with pytest.warns(StabilityWarning):
        ctl = LearningController(params.load("paper"), 1e-3, LearningConfig.paper_experiment())
    assert ctl.stability.pitch.margin == pytest.approx(-28.0)
    assert ctl.config_dict()["stability_margin"] == {"pitch": pytest.approx(-28.0), "yaw": pytest.approx(472.0)}


def test_eq24_equals_the_routh_form_and_predicts_the_roots():
    """Eq. (24) is a1(0) a2(0) - a3(0) expanded; its sign decides stability of Eq. (22)."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        k1, k2, k1d, k2d, ad = rng.uniform(0.1, 60.0, 5)
        a1, a2, a3 = routh_coefficients(k1, k2, k1d, k2d, ad)
        m = eq24_margin(k1, k2, k1d, k2d, ad)
        assert m == pytest.approx(a1 * a2 - a3, rel=1e-9, abs=1e-9)
        s = axis_stability("pitch", k1, k2, k1d, k2d, ad)
        if abs(m) > 1e-6 * (a1 * a2 + a3):
            assert (s.max_real_root < 0) == (m > 0)


def test_zero_disturbance_rate_is_not_hurwitz_though_eq24_is_positive():
    s = axis_stability("yaw", 5.0, 3.0, 4.0, 4.0, 0.0)
    assert s.margin == pytest.approx(15.0) and s.satisfied
    assert not s.hurwitz and s.max_real_root == pytest.approx(0.0, abs=1e-12)


def test_batch_margin_broadcasts():
    m = eq24_margin(np.array([5.0, 8.0]), np.array([3.0, 8.0]), np.array([4.0, 550.0]), np.array([4.0, 50.0]), 1.0)
    np.testing.assert_allclose(m, [32.0, -28.0])


def test_custom_axis_config():
    cfg = LearningConfig(pitch=AxisLearning(k1_0=1.0, k2_0=1.0, k1_des=100.0, k2_des=1.0, alpha_d=1.0))
    with pytest.warns(StabilityWarning):
        rep = check_stability(cfg)
    assert rep.pitch.margin == pytest.approx(1 + (1 + 1 - 100) + 1)
    assert check_stability(cfg, warn=False).pitch.margin == rep.pitch.margin
