"""Sensor realism: encoder quantization, differentiated rates, noise with a seed, rotor lag."""

from __future__ import annotations

import math

import numpy as np

from twin.core import params
from twin.plants.analytic import AnalyticPlant
from twin.plants.sensors import AERO_ENCODER_COUNTS, Realism, RotorLag, SensorModel


def test_quantized_angles_are_whole_counts():
    s = SensorModel(Realism(encoder_counts=AERO_ENCODER_COUNTS), 1e-3)
    a, _ = s.reset([0.123456, -1.0], [0, 0])
    counts = a / (2 * math.pi / np.array(AERO_ENCODER_COUNTS))
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert abs(a[0] - 0.123456) <= math.pi / 2048 and abs(a[1] + 1.0) <= math.pi / 4096


def test_rates_from_encoder_follow_a_ramp_after_the_filter_settles():
    dt = 1e-3
    s = SensorModel(Realism(encoder_counts=AERO_ENCODER_COUNTS, rate_from_encoder=True, rate_filter_hz=20), dt)
    s.reset([0, 0], [0.5, -0.2])
    rates = np.array([s.measure([0.5 * k * dt, -0.2 * k * dt], [0, 0])[1] for k in range(1, 3001)])
    # true rates passed are ignored; the count steps leave a ripple, its mean is the rate
    np.testing.assert_allclose(rates[1000:].mean(axis=0), [0.5, -0.2], atol=0.005)
    assert rates[1000:, 1].std() > 0.01  # quantization is visible in a differentiated rate


def test_noise_is_repeatable_for_a_seed_and_differs_between_seeds():
    def draw(seed):
        s = SensorModel(Realism(noise_std_rad=1e-3, seed=seed), 1e-3)
        s.reset([0, 0], [0, 0])
        return np.array([s.measure([0, 0], [0, 0])[0] for _ in range(100)])
    a, b, c = draw(3), draw(3), draw(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert 0.5e-3 < a.std() < 1.5e-3


def test_rotor_lag_reaches_63_percent_after_one_time_constant():
    lag = RotorLag(0.05, 1e-3)
    for _ in range(50):
        v = lag.step(np.array([10.0, -10.0]))
    np.testing.assert_allclose(v, [10 * (1 - math.exp(-1)), -10 * (1 - math.exp(-1))], rtol=1e-9)


def test_plant_with_lag_applies_the_lagged_voltage():
    plant = AnalyticPlant(params.load("paper"), realism=Realism(rotor_tau_s=0.02))
    plant.reset()
    m = plant.step([20.0, 0.0])
    assert 0 < m.volts[0] < 20.0 * (1 - math.exp(-1e-3 / 0.02)) + 1e-12
